flatvpr_library(NAME em
  SOURCES em_builder.cc
  PUBLIC_DEPS flatvpr::learn flatvpr::map flatvpr::query)
