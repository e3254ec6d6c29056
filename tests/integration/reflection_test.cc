// Server reflection, as grpcurl or grpc_cli use it, against the real server:
// no reflection stubs ship with Debian's gRPC, so the test speaks the
// grpc.reflection.v1alpha protocol through a generic stub with the few
// protobuf fields it needs encoded by hand, and decodes the answers with
// protobuf's UnknownFieldSet (and FileDescriptorProto for the schema).
#include <google/protobuf/descriptor.pb.h>
#include <google/protobuf/unknown_field_set.h>
#include <grpcpp/generic/generic_stub.h>
#include <grpcpp/grpcpp.h>

#include <chrono>
#include <set>
#include <string>
#include <vector>

#include "tests/integration/service_fixture.h"

namespace flatvpr::integration {
namespace {

using google::protobuf::UnknownField;
using google::protobuf::UnknownFieldSet;

constexpr char kReflectionMethod[] =
    "/grpc.reflection.v1alpha.ServerReflection/ServerReflectionInfo";

// One length-delimited protobuf field (wire type 2) with a short payload.
std::string LengthDelimitedField(int number, const std::string& payload) {
  std::string out;
  out.push_back(static_cast<char>((number << 3) | 2));
  size_t length = payload.size();
  do {
    uint8_t byte = length & 0x7f;
    length >>= 7;
    if (length != 0) byte |= 0x80;
    out.push_back(static_cast<char>(byte));
  } while (length != 0);
  return out + payload;
}

// The length-delimited payloads of field `number` in `message`.
std::vector<std::string> Payloads(const std::string& message, int number) {
  UnknownFieldSet fields;
  std::vector<std::string> out;
  if (!fields.ParseFromString(message)) return out;
  for (int i = 0; i < fields.field_count(); ++i) {
    const UnknownField& field = fields.field(i);
    if (field.number() == number && field.type() == UnknownField::TYPE_LENGTH_DELIMITED) {
      out.push_back(field.length_delimited());
    }
  }
  return out;
}

// Sends each request on one ServerReflectionInfo stream and returns the
// answers in order. Every wait is bounded (5 s).
absl::StatusOr<std::vector<std::string>> AskReflection(const std::string& target,
                                                       const std::vector<std::string>& requests) {
  auto channel = grpc::CreateChannel(target, grpc::InsecureChannelCredentials());
  grpc::GenericStub stub(channel);
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(10));
  grpc::CompletionQueue cq;
  std::unique_ptr<grpc::GenericClientAsyncReaderWriter> call =
      stub.PrepareCall(&context, kReflectionMethod, &cq);
  auto wait = [&cq](const char* what) -> absl::Status {
    void* tag = nullptr;
    bool ok = false;
    const auto deadline = std::chrono::system_clock::now() + std::chrono::seconds(5);
    if (cq.AsyncNext(&tag, &ok, deadline) != grpc::CompletionQueue::GOT_EVENT || !ok) {
      return absl::UnavailableError(absl::StrCat("reflection stream: ", what, " failed"));
    }
    return absl::OkStatus();
  };
  call->StartCall(reinterpret_cast<void*>(1));
  if (absl::Status s = wait("start"); !s.ok()) return s;
  std::vector<std::string> answers;
  for (const std::string& request : requests) {
    grpc::Slice slice(request);
    grpc::ByteBuffer out_buffer(&slice, 1);
    call->Write(out_buffer, reinterpret_cast<void*>(2));
    if (absl::Status s = wait("write"); !s.ok()) return s;
    grpc::ByteBuffer in_buffer;
    call->Read(&in_buffer, reinterpret_cast<void*>(3));
    if (absl::Status s = wait("read"); !s.ok()) return s;
    grpc::Slice answer;
    if (!in_buffer.DumpToSingleSlice(&answer).ok()) return absl::InternalError("bad answer");
    answers.emplace_back(reinterpret_cast<const char*>(answer.begin()), answer.size());
  }
  call->WritesDone(reinterpret_cast<void*>(4));
  if (absl::Status s = wait("half-close"); !s.ok()) return s;
  grpc::Status status;
  call->Finish(&status, reinterpret_cast<void*>(5));
  if (absl::Status s = wait("finish"); !s.ok()) return s;
  if (!status.ok()) return absl::InternalError(status.error_message());
  return answers;
}

TEST_F(ServiceTest, ServerReflectionListsTheServicesAndServesTheirSchemas) {
  StartServer();
  // ServerReflectionRequest: list_services = 7; file_containing_symbol = 4.
  absl::StatusOr<std::vector<std::string>> answers = AskReflection(
      server_->target(), {LengthDelimitedField(7, "*"),
                          LengthDelimitedField(4, "flatvpr.v1.QueryService"),
                          LengthDelimitedField(4, "flatvpr.v1.NoSuchService")});
  ASSERT_TRUE(answers.ok()) << answers.status();
  ASSERT_EQ(answers->size(), 3u);

  // ServerReflectionResponse.list_services_response = 6 → service = 1 → name = 1.
  std::set<std::string> services;
  for (const std::string& list : Payloads((*answers)[0], 6)) {
    for (const std::string& service : Payloads(list, 1)) {
      for (const std::string& name : Payloads(service, 1)) services.insert(name);
    }
  }
  for (const char* expected :
       {"flatvpr.v1.SessionService", "flatvpr.v1.AdapterService", "flatvpr.v1.JobService",
        "flatvpr.v1.MapService", "flatvpr.v1.QueryService", "flatvpr.v1.EvaluationService",
        "flatvpr.v1.PoseGraphService",
        "grpc.health.v1.Health", "grpc.reflection.v1alpha.ServerReflection"}) {
    EXPECT_EQ(services.count(expected), 1u) << expected;
  }

  // file_descriptor_response = 4 → file_descriptor_proto = 1 (serialized
  // FileDescriptorProto): the file that defines QueryService, with its methods.
  bool found = false;
  for (const std::string& response : Payloads((*answers)[1], 4)) {
    for (const std::string& file_bytes : Payloads(response, 1)) {
      google::protobuf::FileDescriptorProto file;
      ASSERT_TRUE(file.ParseFromString(file_bytes));
      if (file.name() != "flatvpr/v1/queries.proto") continue;
      EXPECT_EQ(file.package(), "flatvpr.v1");
      ASSERT_EQ(file.service_size(), 1);
      std::set<std::string> methods;
      for (const auto& method : file.service(0).method()) methods.insert(method.name());
      EXPECT_EQ(methods, (std::set<std::string>{"QueryPlace", "QueryPlaceSequence", "QueryPlaceSequenceStream",
                                              "QueryPlaceStream", "Reconstruct"}));
      found = true;
    }
  }
  EXPECT_TRUE(found);

  // An unknown symbol: error_response = 7, no file descriptor.
  EXPECT_TRUE(Payloads((*answers)[2], 4).empty());
  EXPECT_EQ(Payloads((*answers)[2], 7).size(), 1u);
}

}  // namespace
}  // namespace flatvpr::integration
