flatvpr_add_test(NAME common_types_test SOURCES types_test.cc LIBS flatvpr::common)
