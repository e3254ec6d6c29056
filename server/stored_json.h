// The JSON texts the server keeps in storage's *_json columns (adapter
// parameters and metrics, map parameters and metrics, job progress) are the
// proto messages the API reports them as, in protobuf's canonical JSON
// mapping — so a stored row converts back to its API message without a
// second schema. Storage treats them as opaque text.
//
// Thread-safety: pure functions.
#ifndef FLATVPR_SERVER_STORED_JSON_H_
#define FLATVPR_SERVER_STORED_JSON_H_

#include <string>
#include <string_view>

#include <google/protobuf/message.h>
#include <google/protobuf/util/json_util.h>

namespace flatvpr::server {

// `message` as JSON text ("{}" if it cannot be printed, which a valid message never causes).
inline std::string ToStoredJson(const google::protobuf::Message& message) {
  std::string out;
  google::protobuf::util::JsonPrintOptions options;
  options.always_print_primitive_fields = true;
  if (!google::protobuf::util::MessageToJsonString(message, &out, options).ok()) return "{}";
  return out;
}

// Parses text written by ToStoredJson into `message` (cleared first); unknown
// fields are ignored so that older servers read newer rows. False when the
// text is not such JSON (the message is then left cleared).
inline bool FromStoredJson(std::string_view json, google::protobuf::Message* message) {
  message->Clear();
  if (json.empty()) return true;
  google::protobuf::util::JsonParseOptions options;
  options.ignore_unknown_fields = true;
  if (!google::protobuf::util::JsonStringToMessage(
           google::protobuf::StringPiece(json.data(), json.size()), message, options)
           .ok()) {
    message->Clear();
    return false;
  }
  return true;
}

}  // namespace flatvpr::server

#endif  // FLATVPR_SERVER_STORED_JSON_H_
