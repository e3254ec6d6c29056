flatvpr_optional_test(NAME policy_dqn_test SOURCES dqn_test.cc LIBS flatvpr::policy)
flatvpr_optional_test(NAME policy_diffusion_policy_test SOURCES diffusion_policy_test.cc LIBS flatvpr::policy)
