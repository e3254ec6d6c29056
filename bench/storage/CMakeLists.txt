flatvpr_optional_bench(NAME bench_storage SOURCES storage_bench.cc LIBS flatvpr::storage)
