flatvpr_library(NAME learn
  SOURCES adapter.cc adapter_codec.cc losses.cc trainer.cc
  PUBLIC_DEPS OpenMP::OpenMP_CXX
  PRIVATE_DEPS spdlog::spdlog)
