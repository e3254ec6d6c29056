flatvpr_optional_test(NAME nav_socp_test SOURCES socp_test.cc LIBS flatvpr::nav)
flatvpr_optional_test(NAME nav_flat_qp_test SOURCES flat_qp_test.cc LIBS flatvpr::nav)
flatvpr_optional_test(NAME nav_landmark_layer_test SOURCES landmark_layer_test.cc LIBS flatvpr::nav)
flatvpr_optional_test(NAME nav_route_env_test SOURCES route_env_test.cc LIBS flatvpr::nav)
