flatvpr_optional_bench(NAME bench_learn SOURCES learn_bench.cc LIBS flatvpr::learn)
flatvpr_optional_bench(NAME bench_trainer SOURCES trainer_bench.cc LIBS flatvpr::learn)
