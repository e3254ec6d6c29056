// Fuzzes the request validation of the server (server/proto_convert.h): the
// input's first byte picks a request type and a descriptor dimension, the
// rest is parsed as that serialized protobuf message (inputs that do not
// parse are skipped) and handed to the function the handler calls:
//
//   selector % 6   message                  function
//   0              QueryPlaceRequest        PlaceQueryFromProto
//   1              UploadSessionRequest     SessionAssembler::Create (header),
//                                           AddChunk twice + Finish (chunk)
//   2              BuildMapRequest          MapBuildSetupFromProto
//   3              TrainingParameters       TrainingSetupFromProto
//   4              EvaluateMapRequest       EvaluationOptionsFromProto
//   5              (raw bytes)              DescriptorsFromBytes
//
// descriptor_dim = 1 + selector / 6 (1…43). Invariants of accepted requests:
// the documented bounds hold (k, batch size, descriptor shape and finiteness,
// options that pass their own Validate()), and re-sending the same chunk is
// rejected (timestamps must increase across chunks) without changing the
// assembler.
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <string>

#include "fuzz/fuzz_util.h"
#include "server/proto_convert.h"

namespace {

namespace server = flatvpr::server;
namespace v1 = flatvpr::v1;

constexpr int kMaxQueries = 64;
constexpr int64_t kMaxFrames = 4096;

void FuzzQuery(absl::string_view bytes, int descriptor_dim) {
  v1::QueryPlaceRequest request;
  if (!request.ParseFromArray(bytes.data(), static_cast<int>(bytes.size()))) return;
  const absl::StatusOr<server::PlaceQuery> query =
      server::PlaceQueryFromProto(request, descriptor_dim, kMaxQueries);
  if (!query.ok()) return;
  FLATVPR_FUZZ_CHECK(query->k >= 1 && query->k <= server::kMaxQueryK);
  FLATVPR_FUZZ_CHECK(query->descriptors.rows() >= 1 && query->descriptors.rows() <= kMaxQueries);
  FLATVPR_FUZZ_CHECK(query->descriptors.cols() == descriptor_dim);
  FLATVPR_FUZZ_CHECK(query->descriptors.allFinite());
}

void FuzzUpload(absl::string_view bytes, int descriptor_dim) {
  v1::UploadSessionRequest request;
  if (!request.ParseFromArray(bytes.data(), static_cast<int>(bytes.size()))) return;
  if (request.has_header()) {
    const absl::StatusOr<server::SessionAssembler> assembler =
        server::SessionAssembler::Create(request.header(), kMaxFrames);
    if (!assembler.ok()) return;
    FLATVPR_FUZZ_CHECK(assembler->num_frames() == 0);
    FLATVPR_FUZZ_CHECK(server::ValidateSessionHeader(request.header()).ok());
    return;
  }
  if (!request.has_chunk()) return;
  v1::SessionHeader header;
  header.set_name("fuzz");
  header.set_descriptor_dim(descriptor_dim);
  absl::StatusOr<server::SessionAssembler> assembler =
      server::SessionAssembler::Create(header, kMaxFrames);
  FLATVPR_FUZZ_CHECK(assembler.ok());
  const bool accepted = assembler->AddChunk(request.chunk()).ok();
  const int64_t frames = assembler->num_frames();
  FLATVPR_FUZZ_CHECK(frames == (accepted ? request.chunk().frames_size() : 0));
  if (frames > 0) {
    FLATVPR_FUZZ_CHECK(!assembler->AddChunk(request.chunk()).ok());
    FLATVPR_FUZZ_CHECK(assembler->num_frames() == frames);
  }
  const absl::StatusOr<flatvpr::Session> session = assembler->Finish();
  FLATVPR_FUZZ_CHECK(session.ok() == (frames > 0));
  if (!session.ok()) return;
  FLATVPR_FUZZ_CHECK(session->num_frames() == frames);
  FLATVPR_FUZZ_CHECK(static_cast<int64_t>(session->timestamps_s.size()) == frames);
  FLATVPR_FUZZ_CHECK(session->descriptors.rows() == frames);
  FLATVPR_FUZZ_CHECK(session->descriptors.cols() == descriptor_dim);
  FLATVPR_FUZZ_CHECK(session->descriptors.allFinite());
  FLATVPR_FUZZ_CHECK(session->odometry.empty() ||
                     static_cast<int64_t>(session->odometry.size()) == frames);
  for (int64_t i = 1; i < frames; ++i) {
    FLATVPR_FUZZ_CHECK(session->timestamps_s[i] > session->timestamps_s[i - 1]);
  }
}

void FuzzBuildMap(absl::string_view bytes) {
  v1::BuildMapRequest request;
  if (!request.ParseFromArray(bytes.data(), static_cast<int>(bytes.size()))) return;
  const absl::StatusOr<server::MapBuildSetup> setup = server::MapBuildSetupFromProto(request);
  if (!setup.ok()) return;
  FLATVPR_FUZZ_CHECK(std::isfinite(setup->anchor_spacing_m) && setup->anchor_spacing_m > 0.0);
  FLATVPR_FUZZ_CHECK(std::isfinite(setup->polyline_tolerance_m) &&
                     setup->polyline_tolerance_m >= 0.0);
  FLATVPR_FUZZ_CHECK(!setup->em.has_value() || setup->em->Validate().ok());
}

void FuzzTraining(absl::string_view bytes, int descriptor_dim) {
  v1::TrainingParameters params;
  if (!params.ParseFromArray(bytes.data(), static_cast<int>(bytes.size()))) return;
  const absl::StatusOr<server::TrainingSetup> setup =
      server::TrainingSetupFromProto(params, descriptor_dim);
  if (!setup.ok()) return;
  FLATVPR_FUZZ_CHECK(setup->adapter.Validate().ok());
  FLATVPR_FUZZ_CHECK(setup->adapter.descriptor_dim == descriptor_dim);
  FLATVPR_FUZZ_CHECK(setup->trainer.Validate().ok());
  FLATVPR_FUZZ_CHECK(std::isfinite(setup->anchor_spacing_m) && setup->anchor_spacing_m > 0.0);
  v1::TrainingParameters echoed;
  server::TrainingSetupToProto(*setup, &echoed);
  const absl::StatusOr<server::TrainingSetup> again =
      server::TrainingSetupFromProto(echoed, descriptor_dim);
  FLATVPR_FUZZ_CHECK(again.ok());
}

void FuzzEvaluation(absl::string_view bytes) {
  v1::EvaluateMapRequest request;
  if (!request.ParseFromArray(bytes.data(), static_cast<int>(bytes.size()))) return;
  const absl::StatusOr<flatvpr::query::EvaluationOptions> options =
      server::EvaluationOptionsFromProto(request);
  if (!options.ok()) return;
  FLATVPR_FUZZ_CHECK(options->Validate().ok());
}

void FuzzDescriptors(absl::string_view bytes, int descriptor_dim) {
  const absl::StatusOr<flatvpr::DescriptorMatrix> descriptors =
      server::DescriptorsFromBytes(bytes, descriptor_dim, "fuzz");
  if (!descriptors.ok()) return;
  FLATVPR_FUZZ_CHECK(descriptors->cols() == descriptor_dim);
  FLATVPR_FUZZ_CHECK(static_cast<size_t>(descriptors->size()) * 4 == bytes.size());
  FLATVPR_FUZZ_CHECK(descriptors->allFinite());
  FLATVPR_FUZZ_CHECK(server::DescriptorsToBytes(*descriptors) == std::string(bytes));
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size == 0) return 0;
  const int selector = data[0];
  const int descriptor_dim = 1 + selector / 6;
  const absl::string_view rest = flatvpr::fuzz::AsText(data + 1, size - 1);
  switch (selector % 6) {
    case 0:
      FuzzQuery(rest, descriptor_dim);
      break;
    case 1:
      FuzzUpload(rest, descriptor_dim);
      break;
    case 2:
      FuzzBuildMap(rest);
      break;
    case 3:
      FuzzTraining(rest, descriptor_dim);
      break;
    case 4:
      FuzzEvaluation(rest);
      break;
    default:
      FuzzDescriptors(rest, descriptor_dim);
      break;
  }
  return 0;
}
