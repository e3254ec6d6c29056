flatvpr_optional_bench(NAME bench_mcl SOURCES mcl_bench.cc LIBS flatvpr::mcl flatvpr::sim flatvpr::query)
