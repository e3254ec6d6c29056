flatvpr_optional_bench(NAME bench_policy SOURCES policy_bench.cc LIBS flatvpr::policy)
