flatvpr_optional_test(NAME sim_world_test SOURCES world_test.cc LIBS flatvpr::sim)
flatvpr_optional_test(NAME sim_render_test SOURCES render_test.cc LIBS flatvpr::sim)
