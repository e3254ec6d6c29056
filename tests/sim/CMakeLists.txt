flatvpr_optional_test(NAME sim_world_test SOURCES world_test.cc LIBS flatvpr::sim)
