#include "core/learn/adapter_codec.h"

#include <array>
#include <bit>
#include <cmath>
#include <cstring>
#include <utility>
#include <vector>

#include "absl/status/status.h"
#include "absl/strings/escaping.h"
#include "absl/strings/str_cat.h"
#include "core/common/byte_codec.h"
#include "core/common/float16.h"
#include "core/common/status_macros.h"

namespace flatvpr::learn {
namespace {

constexpr size_t kHeaderPrefixBytes = 20;  // magic, version, total size
constexpr size_t kChecksumBytes = 4;
constexpr int kNumTensors = 10;
// The version written for each weight storage: float32 keeps version 1, the
// layout older readers know.
constexpr uint32_t kFloat32Version = 1;
constexpr uint32_t kFloat16Version = 2;

absl::Status CheckMagicAndVersion(std::string_view bytes, uint32_t* version) {
  const std::string_view magic(kAdapterMagic, sizeof(kAdapterMagic));
  if (bytes.size() < magic.size()) {
    if (magic.substr(0, bytes.size()) == bytes) {
      return absl::DataLossError(
          absl::StrCat("adapter data truncated in the magic (", bytes.size(), " bytes)"));
    }
    return absl::InvalidArgumentError("not a FlatVPR adapter: wrong magic (expected \"FVPRADPT\")");
  }
  if (bytes.substr(0, magic.size()) != magic) {
    return absl::InvalidArgumentError("not a FlatVPR adapter: wrong magic (expected \"FVPRADPT\")");
  }
  ByteReader reader(bytes.substr(magic.size()), "adapter data");
  FLATVPR_RETURN_IF_ERROR(reader.U32("format version", version));
  if (*version == 0) return absl::DataLossError("adapter format version 0 is invalid");
  if (*version > kAdapterFormatVersion) {
    return absl::FailedPreconditionError(absl::StrCat("adapter format version ", *version,
                                                      " is newer than the newest supported (",
                                                      kAdapterFormatVersion, ")"));
  }
  return absl::OkStatus();
}

absl::Status CheckSizeAndChecksum(std::string_view bytes) {
  ByteReader reader(bytes, "adapter data");
  std::string_view skipped;
  FLATVPR_RETURN_IF_ERROR(reader.Bytes(12, "header", &skipped));
  uint64_t total_size = 0;
  FLATVPR_RETURN_IF_ERROR(reader.U64("total size", &total_size));
  if (total_size != bytes.size()) {
    return absl::DataLossError(absl::StrCat("adapter data is ", bytes.size(),
                                            " bytes but its header says ", total_size,
                                            total_size > bytes.size() ? " (truncated)" : ""));
  }
  if (bytes.size() < kHeaderPrefixBytes + kChecksumBytes) {
    return absl::DataLossError("adapter data truncated before the checksum");
  }
  const size_t body = bytes.size() - kChecksumBytes;
  ByteReader tail(bytes.substr(body), "adapter data");
  uint32_t stored = 0;
  FLATVPR_RETURN_IF_ERROR(tail.U32("checksum", &stored));
  const uint32_t computed = Crc32(bytes.substr(0, body));
  if (stored != computed) {
    return absl::DataLossError(absl::StrCat("adapter checksum mismatch: stored ", absl::Hex(stored),
                                            ", computed ", absl::Hex(computed)));
  }
  return absl::OkStatus();
}

absl::Status ReadWeightStorage(ByteReader* reader, FloatStorage* storage) {
  uint8_t code = 0;
  FLATVPR_RETURN_IF_ERROR(reader->U8("weight storage", &code));
  if (code != static_cast<uint8_t>(FloatStorage::kFloat32) &&
      code != static_cast<uint8_t>(FloatStorage::kFloat16)) {
    return absl::DataLossError(absl::StrCat("adapter weight storage code ", static_cast<int>(code),
                                            " is unknown (0 = float32, 1 = float16)"));
  }
  *storage = static_cast<FloatStorage>(code);
  return absl::OkStatus();
}

absl::Status ReadTensor(ByteReader* reader, FloatStorage storage, const char* expected_name,
                        float* data, int64_t expected_count) {
  uint32_t name_length = 0;
  FLATVPR_RETURN_IF_ERROR(reader->U32("tensor name length", &name_length));
  if (name_length > kMaxAdapterTensorNameBytes) {
    return absl::DataLossError(absl::StrCat("adapter tensor name length ", name_length, " exceeds ",
                                            kMaxAdapterTensorNameBytes, " (expected tensor ",
                                            expected_name, ")"));
  }
  std::string_view name;
  FLATVPR_RETURN_IF_ERROR(reader->Bytes(name_length, "tensor name", &name));
  if (name != expected_name) {
    return absl::DataLossError(absl::StrCat(
        "adapter tensor \"", absl::CHexEscape(absl::string_view(name.data(), name.size())),
        "\" found where tensor ", expected_name, " was expected"));
  }
  uint64_t count = 0;
  FLATVPR_RETURN_IF_ERROR(reader->U64("tensor element count", &count));
  if (count != static_cast<uint64_t>(expected_count)) {
    return absl::DataLossError(absl::StrCat("adapter tensor ", expected_name, " has ", count,
                                            " elements but the config needs ", expected_count));
  }
  if (reader->remaining() / BytesPerValue(storage) < count) {
    return absl::DataLossError(absl::StrCat("adapter data truncated in tensor ", expected_name));
  }
  if (storage == FloatStorage::kFloat32) {
    reader->F32Unchecked(expected_count, data);
  } else {
    std::string_view halves;
    FLATVPR_RETURN_IF_ERROR(reader->Bytes(2 * count, expected_name, &halves));
    for (int64_t i = 0; i < expected_count; ++i) {
      const uint16_t bits = static_cast<uint16_t>(static_cast<uint8_t>(halves[2 * i]) |
                                                  static_cast<uint8_t>(halves[2 * i + 1]) << 8);
      data[i] = Float16BitsToFloat(bits);
    }
  }
  for (int64_t i = 0; i < expected_count; ++i) {
    if (!std::isfinite(data[i])) {
      return absl::DataLossError(absl::StrCat("adapter tensor ", expected_name, " element ", i,
                                              " is ", std::isnan(data[i]) ? "NaN" : "infinite"));
    }
  }
  return absl::OkStatus();
}

}  // namespace

std::string EncodeAdapter(const Adapter& adapter, const AdapterBuildInfo& info) {
  const AdapterConfig& config = adapter.config();
  ByteWriter w;
  w.Bytes(std::string_view(kAdapterMagic, sizeof(kAdapterMagic)));
  const bool float16 = info.weight_storage == FloatStorage::kFloat16;
  w.U32(float16 ? kFloat16Version : kFloat32Version);
  w.U64(0);  // total size, patched below
  w.U32(static_cast<uint32_t>(config.descriptor_dim));
  w.U32(static_cast<uint32_t>(config.hidden_dim));
  w.F64(config.residual_scale);
  w.F64(config.last_layer_init_scale);
  w.U8(adapter.is_identity() ? 1 : 0);
  if (float16) w.U8(static_cast<uint8_t>(FloatStorage::kFloat16));
  w.U32(static_cast<uint32_t>(info.build_parameters_json.size()));
  w.Bytes(info.build_parameters_json);
  w.U32(adapter.is_identity() ? 0 : kNumTensors);
  if (!adapter.is_identity()) {
    adapter.params().ForEach([&w, float16](const char* name, const float* data, int64_t size) {
      const std::string_view name_view(name);
      w.U32(static_cast<uint32_t>(name_view.size()));
      w.Bytes(name_view);
      w.U64(static_cast<uint64_t>(size));
      if (float16) {
        for (int64_t i = 0; i < size; ++i) {
          const uint16_t bits = FloatToFloat16BitsSaturating(data[i]);
          w.U8(static_cast<uint8_t>(bits));
          w.U8(static_cast<uint8_t>(bits >> 8));
        }
      } else {
        for (int64_t i = 0; i < size; ++i) w.F32(data[i]);
      }
    });
  }
  w.PatchU64(12, w.out().size() + kChecksumBytes);
  w.U32(Crc32(w.out()));
  return std::move(w.out());
}

absl::StatusOr<DecodedAdapter> DecodeAdapter(std::string_view bytes,
                                             std::optional<int> expected_descriptor_dim) {
  uint32_t version = 0;
  FLATVPR_RETURN_IF_ERROR(CheckMagicAndVersion(bytes, &version));
  FLATVPR_RETURN_IF_ERROR(CheckSizeAndChecksum(bytes));

  const size_t payload_end = bytes.size() - kChecksumBytes;
  ByteReader reader(bytes.substr(0, payload_end), "adapter data");
  std::string_view skipped;
  FLATVPR_RETURN_IF_ERROR(reader.Bytes(kHeaderPrefixBytes, "header", &skipped));
  uint32_t descriptor_dim = 0;
  uint32_t hidden_dim = 0;
  AdapterConfig config;
  FLATVPR_RETURN_IF_ERROR(reader.U32("descriptor_dim", &descriptor_dim));
  FLATVPR_RETURN_IF_ERROR(reader.U32("hidden_dim", &hidden_dim));
  FLATVPR_RETURN_IF_ERROR(reader.F64("residual_scale", &config.residual_scale));
  FLATVPR_RETURN_IF_ERROR(reader.F64("last_layer_init_scale", &config.last_layer_init_scale));
  // Range-check before narrowing to int: Validate bounds both dims.
  constexpr uint32_t kIntMax = 0x7FFFFFFFu;
  config.descriptor_dim = descriptor_dim > kIntMax ? -1 : static_cast<int>(descriptor_dim);
  config.hidden_dim = hidden_dim > kIntMax ? -1 : static_cast<int>(hidden_dim);
  if (const absl::Status valid = config.Validate(); !valid.ok()) {
    return absl::DataLossError(absl::StrCat("adapter config is invalid: ", valid.message()));
  }
  uint8_t identity_flag = 0;
  FLATVPR_RETURN_IF_ERROR(reader.U8("is_identity", &identity_flag));
  if (identity_flag > 1) {
    return absl::DataLossError(absl::StrCat("adapter is_identity flag is ",
                                            static_cast<int>(identity_flag), ", not 0 or 1"));
  }
  FloatStorage weight_storage = FloatStorage::kFloat32;
  if (version >= 2) {
    FLATVPR_RETURN_IF_ERROR(ReadWeightStorage(&reader, &weight_storage));
  }
  uint32_t build_length = 0;
  FLATVPR_RETURN_IF_ERROR(reader.U32("build parameters length", &build_length));
  if (build_length > kMaxAdapterBuildParametersBytes) {
    return absl::DataLossError(absl::StrCat("adapter build parameters length ", build_length,
                                            " exceeds ", kMaxAdapterBuildParametersBytes));
  }
  std::string_view build_parameters;
  FLATVPR_RETURN_IF_ERROR(reader.Bytes(build_length, "build parameters", &build_parameters));
  uint32_t num_tensors = 0;
  FLATVPR_RETURN_IF_ERROR(reader.U32("tensor count", &num_tensors));
  const uint32_t expected_tensors = identity_flag ? 0 : kNumTensors;
  if (num_tensors != expected_tensors) {
    return absl::DataLossError(
        absl::StrCat("adapter has ", num_tensors, " tensors, expected ", expected_tensors));
  }

  DecodedAdapter decoded;
  decoded.format_version = version;
  decoded.info.build_parameters_json = std::string(build_parameters);
  decoded.info.weight_storage = weight_storage;
  if (identity_flag) {
    decoded.adapter = Adapter::Identity(config.descriptor_dim);
  } else {
    // Guard before allocating: the weights must fit in what is left.
    const int64_t d = config.descriptor_dim;
    const int64_t h = config.hidden_dim;
    const int64_t num_scalars = 2 * d * h + h * h + 6 * h + d;
    if (static_cast<uint64_t>(num_scalars) > reader.remaining() / BytesPerValue(weight_storage)) {
      return absl::DataLossError(absl::StrCat("adapter with descriptor_dim ", d, " and hidden_dim ",
                                              h, " needs ", num_scalars, " weights but only ",
                                              reader.remaining(), " bytes remain"));
    }
    Adapter::Params params = Adapter::Params::Zero(config);
    absl::Status status = absl::OkStatus();
    params.ForEach([&](const char* name, float* data, int64_t size) {
      if (status.ok()) status = ReadTensor(&reader, weight_storage, name, data, size);
    });
    FLATVPR_RETURN_IF_ERROR(status);
    decoded.adapter = Adapter::FromParams(config, std::move(params));
  }
  if (reader.remaining() != 0) {
    return absl::DataLossError(absl::StrCat("adapter data has ", reader.remaining(),
                                            " unexpected bytes after the last tensor"));
  }
  if (expected_descriptor_dim.has_value() && *expected_descriptor_dim != config.descriptor_dim) {
    return absl::InvalidArgumentError(absl::StrCat("adapter descriptor_dim ", config.descriptor_dim,
                                                   " does not match the expected descriptor_dim ",
                                                   *expected_descriptor_dim));
  }
  return decoded;
}

}  // namespace flatvpr::learn
