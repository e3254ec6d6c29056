flatvpr_optional_test(NAME policy_dqn_test SOURCES dqn_test.cc LIBS flatvpr::policy)
