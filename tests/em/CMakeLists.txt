flatvpr_optional_test(NAME em_builder_test SOURCES em_builder_test.cc LIBS flatvpr::em flatvpr::sim)
