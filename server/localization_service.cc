#include "server/localization_service.h"

#include <cmath>
#include <memory>
#include <optional>
#include <utility>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "core/common/status_macros.h"
#include "server/auth.h"
#include "server/localization_convert.h"
#include "server/proto_convert.h"
#include "server/query_service.h"
#include "server/request_response_reactor.h"
#include "proto/status_mapping.h"

namespace flatvpr::server {
namespace {

// One Localize stream: each message updates the filter and is answered.
// The filter exists from the start message to the stream's end.
class LocalizeReactor final
    : public RequestResponseReactor<v1::LocalizeRequest, v1::LocalizeResponse> {
 public:
  LocalizeReactor(ServerState* state, grpc::CallbackServerContext* context) : state_(state) {
    if (grpc::Status admit = state_->Admit(*context, "Localize", &ticket_);
        !admit.ok()) {
      Finish(admit);
      return;
    }
    const int64_t max_streams = state_->config.limits.max_localize_streams;
    if (state_->localize_streams.fetch_add(1) >= max_streams) {
      state_->localize_streams.fetch_sub(1);
      Finish(grpc::Status(grpc::StatusCode::RESOURCE_EXHAUSTED,
                          absl::StrCat("too many Localize streams open (max_localize_streams ",
                                       max_streams, ")")));
      return;
    }
    counted_ = true;
    Begin(state_->streams.Register(context));
  }

  ~LocalizeReactor() override {
    if (counted_) state_->localize_streams.fetch_sub(1);
  }

 private:
  absl::Status Answer(const v1::LocalizeRequest& request,
                      v1::LocalizeResponse* response) override {
    response->set_request_tag(request.request_tag());
    return Handle(request, response);
  }

  // Applies `request` to the filter and fills `*response`.
  absl::Status Handle(const v1::LocalizeRequest& request, v1::LocalizeResponse* response) {
    using Payload = v1::LocalizeRequest::PayloadCase;
    const Payload payload = request.payload_case();
    if (!filter_.has_value()) {
      if (payload != Payload::kStart) {
        return absl::InvalidArgumentError(
            "the first message of a Localize stream must carry `start`");
      }
      return Start(request.start(), response);
    }
    ++step_;
    response->set_step(step_);
    switch (payload) {
      case Payload::kStart:
        return absl::InvalidArgumentError(
            absl::StrCat("message ", step_, ": `start` again (a stream localizes on one map; "
                         "open a new stream)"));
      case Payload::kOdometry: {
        const v1::Pose2& odometry = request.odometry();
        FLATVPR_RETURN_IF_ERROR(ValidateOdometry(odometry, absl::StrCat("message ", step_, ": odometry")));
        FLATVPR_ASSIGN_OR_RETURN(mcl::LocalizerStats stats,
                                 filter_->Predict(PoseFromProto(odometry)));
        response->set_kind(v1::LOCALIZE_UPDATE_KIND_ODOMETRY);
        return Fill(stats, response);
      }
      case Payload::kDescriptorF32: {
        raw_.resize(1, map_->descriptor_dim());
        FLATVPR_RETURN_IF_ERROR(DescriptorRowFromBytes(
            request.descriptor_f32(), "message", step_,
            absl::Span<float>(raw_.data(), static_cast<size_t>(raw_.cols()))));
        const DescriptorMatrix adapted = map_->Rectify(raw_);
        FLATVPR_ASSIGN_OR_RETURN(mcl::LocalizerStats stats,
                                 filter_->Correct(adapted.row(0).transpose()));
        response->set_kind(v1::LOCALIZE_UPDATE_KIND_OBSERVATION);
        return Fill(stats, response);
      }
      case Payload::kHeadingRad: {
        FLATVPR_RETURN_IF_ERROR(
            ValidateHeading(request.heading_rad(), absl::StrCat("message ", step_, ": heading_rad")));
        filter_->SetHeading(request.heading_rad());
        response->set_kind(v1::LOCALIZE_UPDATE_KIND_HEADING);
        return Fill(filter_->Current(), response);
      }
      case Payload::PAYLOAD_NOT_SET:
        break;
    }
    return absl::InvalidArgumentError(
        absl::StrCat("message ", step_, ": empty (no odometry, descriptor_f32 or heading_rad)"));
  }

  absl::Status Start(const v1::LocalizeStart& start, v1::LocalizeResponse* response) {
    FLATVPR_ASSIGN_OR_RETURN(LocalizeSetup setup,
                             LocalizeSetupFromProto(start, static_cast<int>(std::min<int64_t>(
                                 state_->config.limits.max_localize_particles,
                                 std::numeric_limits<int>::max()))));
    FLATVPR_ASSIGN_OR_RETURN(map_, GetLoadedMap(state_, setup.map_id));
    if (map_->calibration().has_value()) ApplyCalibration(*map_->calibration(), &setup);
    std::optional<mcl::Localizer> filter;
    if (setup.route_grid) {
      FLATVPR_ASSIGN_OR_RETURN(
          mcl::RouteGridFilter grid,
          mcl::RouteGridFilter::Create(map_->observation_model(), RouteGridOptionsOf(setup)));
      filter.emplace(std::move(grid));
    } else {
      FLATVPR_ASSIGN_OR_RETURN(
          mcl::MonteCarloLocalizer mcl_filter,
          mcl::MonteCarloLocalizer::Create(map_->observation_model(), setup.options));
      filter.emplace(std::move(mcl_filter));
    }
    if (setup.gaussian_prior) {
      const absl::Status prior =
          filter->InitializeGaussian(setup.prior_mean, setup.prior_covariance);
      if (!prior.ok()) return absl::InvalidArgumentError(absl::StrCat("start.prior: ", prior.message()));
    } else {
      filter->InitializeGlobal(setup.heading_rad);
    }
    filter_ = std::move(filter);
    snapshot_every_ = setup.snapshot_every;
    snapshot_max_particles_ = setup.snapshot_max_particles;
    response->set_step(0);
    response->set_kind(v1::LOCALIZE_UPDATE_KIND_START);
    return Fill(filter_->Current(), response);
  }

  absl::Status Fill(const mcl::LocalizerStats& stats, v1::LocalizeResponse* response) {
    // The bounds on every input keep the filter finite; should an estimate
    // still leave the finite numbers, the stream ends rather than answer it.
    const mcl::LocalizationEstimate& e = stats.estimate;
    if (!std::isfinite(e.pose.x_m) || !std::isfinite(e.pose.y_m) ||
        !std::isfinite(e.pose.theta_rad) || !e.covariance.allFinite()) {
      return absl::InvalidArgumentError(absl::StrCat(
          "message ", step_, ": the filter's estimate is no longer finite after this input; "
          "the stream ends (start a new one)"));
    }
    EstimateToProto(stats.estimate, *map_->observation_model(), response);
    response->set_effective_sample_size(stats.effective_sample_size);
    response->set_num_particles(stats.num_particles);
    response->set_resampled(stats.resampled);
    response->set_num_injected(stats.num_injected);
    response->set_log_mean_likelihood(stats.log_mean_likelihood);
    if (snapshot_every_ > 0 && step_ % snapshot_every_ == 0) {
      SnapshotToProto(filter_->Particles(), snapshot_max_particles_, response);
    }
    return CheckAnswerSize(*response, state_->config.max_message_bytes,
                           "lower snapshot_max_particles");
  }

  ServerState* state_;
  Admission::Ticket ticket_;
  bool counted_ = false;
  std::shared_ptr<const LoadedMap> map_;
  std::optional<mcl::Localizer> filter_;
  int64_t step_ = 0;
  int snapshot_every_ = 0;
  int snapshot_max_particles_ = 500;
  DescriptorMatrix raw_;
};

}  // namespace

grpc::ServerBidiReactor<v1::LocalizeRequest, v1::LocalizeResponse>*
LocalizationServiceImpl::Localize(grpc::CallbackServerContext* context) {
  return new LocalizeReactor(state_, context);
}

}  // namespace flatvpr::server
