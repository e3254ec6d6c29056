flatvpr_optional_test(NAME mcl_random_test SOURCES random_test.cc LIBS flatvpr::mcl)
flatvpr_optional_test(NAME mcl_resampling_test SOURCES resampling_test.cc LIBS flatvpr::mcl)
flatvpr_optional_test(NAME mcl_route_observation_model_test
  SOURCES route_observation_model_test.cc LIBS flatvpr::mcl)
flatvpr_optional_test(NAME mcl_monte_carlo_localizer_test
  SOURCES monte_carlo_localizer_test.cc LIBS flatvpr::mcl)
flatvpr_optional_test(NAME mcl_route_grid_filter_test
  SOURCES route_grid_filter_test.cc LIBS flatvpr::mcl)
