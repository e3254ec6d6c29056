# Monte Carlo localization on sparse FlatVPR maps (DESIGN.md §6, issue 6).
flatvpr_library(NAME mcl
  SOURCES random.cc route_observation_model.cc resampling.cc observation_likelihood.cc
          localization_state.cc monte_carlo_localizer.cc route_grid_filter.cc localizer.cc
  PUBLIC_DEPS flatvpr::map)
