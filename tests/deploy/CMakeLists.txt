# deploy/: the deployment files checked with the tools this machine has
# (systemd-analyze, yamllint, the structure of the Kubernetes manifests and
# of the Containerfile, its runtime packages against the built binary) and
# the real flatvpr-server started with the example configs on loopback, then
# stopped with SIGTERM. Missing tools are reported as SKIP, not failures.
if(TARGET flatvpr-server)
  add_test(NAME deploy_check
    COMMAND ${PROJECT_SOURCE_DIR}/deploy/check --server-binary $<TARGET_FILE:flatvpr-server>)
  set_tests_properties(deploy_check PROPERTIES LABELS large TIMEOUT 120)
endif()
