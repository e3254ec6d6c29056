flatvpr_add_test(NAME tools_season_table_test SOURCES season_table_test.cc
  LIBS flatvpr::bench_table flatvpr::sim LABEL medium)
flatvpr_add_test(NAME tools_frontier_test SOURCES frontier_test.cc
  LIBS flatvpr::bench_table flatvpr::sim LABEL medium)
