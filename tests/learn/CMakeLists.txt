flatvpr_optional_test(NAME learn_adapter_test SOURCES adapter_test.cc LIBS flatvpr::learn)
flatvpr_optional_test(NAME learn_adapter_codec_test SOURCES adapter_codec_test.cc LIBS flatvpr::learn)
flatvpr_optional_test(NAME learn_losses_test SOURCES losses_test.cc LIBS flatvpr::learn)
flatvpr_optional_test(NAME learn_trainer_test SOURCES trainer_test.cc LIBS flatvpr::learn)
