flatvpr_optional_bench(NAME bench_map SOURCES map_bench.cc LIBS flatvpr::map)
