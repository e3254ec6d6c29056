flatvpr_library(NAME sim
  SOURCES world.cc)
