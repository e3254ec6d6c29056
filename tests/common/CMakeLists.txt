flatvpr_add_test(NAME common_types_test SOURCES types_test.cc LIBS flatvpr::common)
flatvpr_add_test(NAME common_byte_codec_test SOURCES byte_codec_test.cc LIBS flatvpr::common)
flatvpr_add_test(NAME common_float16_test SOURCES float16_test.cc LIBS flatvpr::common)
flatvpr_add_test(NAME common_text_test SOURCES text_test.cc LIBS flatvpr::common)
