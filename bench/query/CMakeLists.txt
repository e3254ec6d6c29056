flatvpr_optional_bench(NAME bench_query SOURCES query_bench.cc LIBS flatvpr::query flatvpr::sim)
