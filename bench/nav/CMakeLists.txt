flatvpr_optional_bench(NAME bench_nav SOURCES nav_bench.cc LIBS flatvpr::nav)
