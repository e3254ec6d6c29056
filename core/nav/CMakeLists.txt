# Active navigation on FlatVPR maps (DESIGN.md §8, issue 16): the landmark
# layer, the route POMDP and its baselines, and the FlatQP trajectory planner
# (a small second-order-cone interior-point solver). The learned policies
# (libtorch) will live in their own library here, so that nothing else in
# core depends on libtorch.
flatvpr_library(NAME nav
  SOURCES socp.cc flat_qp.cc landmark_layer.cc route_env.cc baselines.cc flat_qp_policy.cc
          observation.cc
  PUBLIC_DEPS flatvpr::mcl flatvpr::query flatvpr::sim)
