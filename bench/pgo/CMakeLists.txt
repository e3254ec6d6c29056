flatvpr_optional_bench(NAME bench_pgo SOURCES pgo_bench.cc LIBS flatvpr::pgo flatvpr::io absl::strings)
if(TARGET bench_pgo)
  target_compile_definitions(bench_pgo PRIVATE FLATVPR_SHARED_DIR="${PROJECT_SOURCE_DIR}/../shared")
endif()
