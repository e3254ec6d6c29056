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
#include "core/common/status_macros.h"

namespace flatvpr::learn {
namespace {

constexpr size_t kHeaderPrefixBytes = 20;  // magic, version, total size
constexpr size_t kChecksumBytes = 4;
constexpr int kNumTensors = 10;

constexpr std::array<uint32_t, 256> MakeCrc32Table() {
  std::array<uint32_t, 256> table{};
  for (uint32_t i = 0; i < 256; ++i) {
    uint32_t c = i;
    for (int bit = 0; bit < 8; ++bit) c = (c & 1u) ? 0xEDB88320u ^ (c >> 1) : c >> 1;
    table[i] = c;
  }
  return table;
}
constexpr std::array<uint32_t, 256> kCrc32Table = MakeCrc32Table();

// Appends little-endian integers and IEEE floats.
class Writer {
 public:
  void Bytes(std::string_view data) { out_.append(data); }
  void U8(uint8_t v) { out_.push_back(static_cast<char>(v)); }
  void U32(uint32_t v) {
    for (int i = 0; i < 4; ++i) U8(static_cast<uint8_t>(v >> (8 * i)));
  }
  void U64(uint64_t v) {
    for (int i = 0; i < 8; ++i) U8(static_cast<uint8_t>(v >> (8 * i)));
  }
  void F32(float v) { U32(std::bit_cast<uint32_t>(v)); }
  void F64(double v) { U64(std::bit_cast<uint64_t>(v)); }
  void PatchU64(size_t offset, uint64_t v) {
    for (int i = 0; i < 8; ++i)
      out_[offset + i] = static_cast<char>(static_cast<uint8_t>(v >> (8 * i)));
  }
  std::string& out() { return out_; }

 private:
  std::string out_;
};

// Bounds-checked little-endian reads; every failure names the field.
class Reader {
 public:
  explicit Reader(std::string_view data) : data_(data) {}

  size_t offset() const { return offset_; }
  size_t remaining() const { return data_.size() - offset_; }

  absl::Status Bytes(size_t n, const char* field, std::string_view* out) {
    FLATVPR_RETURN_IF_ERROR(Need(n, field));
    *out = data_.substr(offset_, n);
    offset_ += n;
    return absl::OkStatus();
  }
  absl::Status U8(const char* field, uint8_t* out) {
    FLATVPR_RETURN_IF_ERROR(Need(1, field));
    *out = Byte(offset_++);
    return absl::OkStatus();
  }
  absl::Status U32(const char* field, uint32_t* out) {
    FLATVPR_RETURN_IF_ERROR(Need(4, field));
    uint32_t v = 0;
    for (int i = 0; i < 4; ++i) v |= static_cast<uint32_t>(Byte(offset_ + i)) << (8 * i);
    offset_ += 4;
    *out = v;
    return absl::OkStatus();
  }
  absl::Status U64(const char* field, uint64_t* out) {
    FLATVPR_RETURN_IF_ERROR(Need(8, field));
    uint64_t v = 0;
    for (int i = 0; i < 8; ++i) v |= static_cast<uint64_t>(Byte(offset_ + i)) << (8 * i);
    offset_ += 8;
    *out = v;
    return absl::OkStatus();
  }
  absl::Status F64(const char* field, double* out) {
    uint64_t bits = 0;
    FLATVPR_RETURN_IF_ERROR(U64(field, &bits));
    *out = std::bit_cast<double>(bits);
    return absl::OkStatus();
  }
  // `n` floats; the caller has checked that they fit.
  void F32Unchecked(int64_t n, float* out) {
    for (int64_t k = 0; k < n; ++k) {
      uint32_t v = 0;
      for (int i = 0; i < 4; ++i) v |= static_cast<uint32_t>(Byte(offset_ + i)) << (8 * i);
      offset_ += 4;
      out[k] = std::bit_cast<float>(v);
    }
  }

 private:
  uint8_t Byte(size_t i) const { return static_cast<uint8_t>(data_[i]); }
  absl::Status Need(size_t n, const char* field) const {
    if (n > remaining()) {
      return absl::DataLossError(absl::StrCat("adapter data truncated while reading ", field,
                                              " at offset ", offset_, " (need ", n, " bytes, ",
                                              remaining(), " left)"));
    }
    return absl::OkStatus();
  }

  std::string_view data_;
  size_t offset_ = 0;
};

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
  Reader reader(bytes.substr(magic.size()));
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
  Reader reader(bytes);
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
  Reader tail(bytes.substr(body));
  uint32_t stored = 0;
  FLATVPR_RETURN_IF_ERROR(tail.U32("checksum", &stored));
  const uint32_t computed = internal::Crc32(bytes.substr(0, body));
  if (stored != computed) {
    return absl::DataLossError(absl::StrCat("adapter checksum mismatch: stored ", absl::Hex(stored),
                                            ", computed ", absl::Hex(computed)));
  }
  return absl::OkStatus();
}

absl::Status ReadTensor(Reader* reader, const char* expected_name, float* data,
                        int64_t expected_count) {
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
  if (reader->remaining() / 4 < count) {
    return absl::DataLossError(absl::StrCat("adapter data truncated in tensor ", expected_name));
  }
  reader->F32Unchecked(expected_count, data);
  for (int64_t i = 0; i < expected_count; ++i) {
    if (!std::isfinite(data[i])) {
      return absl::DataLossError(absl::StrCat("adapter tensor ", expected_name, " element ", i,
                                              " is ", std::isnan(data[i]) ? "NaN" : "infinite"));
    }
  }
  return absl::OkStatus();
}

}  // namespace

namespace internal {
uint32_t Crc32(std::string_view data) {
  uint32_t crc = 0xFFFFFFFFu;
  for (const char c : data) crc = kCrc32Table[(crc ^ static_cast<uint8_t>(c)) & 0xFFu] ^ (crc >> 8);
  return crc ^ 0xFFFFFFFFu;
}
}  // namespace internal

std::string EncodeAdapter(const Adapter& adapter, const AdapterBuildInfo& info) {
  const AdapterConfig& config = adapter.config();
  Writer w;
  w.Bytes(std::string_view(kAdapterMagic, sizeof(kAdapterMagic)));
  w.U32(kAdapterFormatVersion);
  w.U64(0);  // total size, patched below
  w.U32(static_cast<uint32_t>(config.descriptor_dim));
  w.U32(static_cast<uint32_t>(config.hidden_dim));
  w.F64(config.residual_scale);
  w.F64(config.last_layer_init_scale);
  w.U8(adapter.is_identity() ? 1 : 0);
  w.U32(static_cast<uint32_t>(info.build_parameters_json.size()));
  w.Bytes(info.build_parameters_json);
  w.U32(adapter.is_identity() ? 0 : kNumTensors);
  if (!adapter.is_identity()) {
    adapter.params().ForEach([&w](const char* name, const float* data, int64_t size) {
      const std::string_view name_view(name);
      w.U32(static_cast<uint32_t>(name_view.size()));
      w.Bytes(name_view);
      w.U64(static_cast<uint64_t>(size));
      for (int64_t i = 0; i < size; ++i) w.F32(data[i]);
    });
  }
  w.PatchU64(12, w.out().size() + kChecksumBytes);
  w.U32(internal::Crc32(w.out()));
  return std::move(w.out());
}

absl::StatusOr<DecodedAdapter> DecodeAdapter(std::string_view bytes,
                                             std::optional<int> expected_descriptor_dim) {
  uint32_t version = 0;
  FLATVPR_RETURN_IF_ERROR(CheckMagicAndVersion(bytes, &version));
  FLATVPR_RETURN_IF_ERROR(CheckSizeAndChecksum(bytes));

  const size_t payload_end = bytes.size() - kChecksumBytes;
  Reader reader(bytes.substr(0, payload_end));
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
  if (identity_flag) {
    decoded.adapter = Adapter::Identity(config.descriptor_dim);
  } else {
    // Guard before allocating: the weights must fit in what is left.
    const int64_t d = config.descriptor_dim;
    const int64_t h = config.hidden_dim;
    const int64_t num_scalars = 2 * d * h + h * h + 6 * h + d;
    if (static_cast<uint64_t>(num_scalars) > reader.remaining() / 4) {
      return absl::DataLossError(absl::StrCat("adapter with descriptor_dim ", d, " and hidden_dim ",
                                              h, " needs ", num_scalars, " weights but only ",
                                              reader.remaining(), " bytes remain"));
    }
    Adapter::Params params = Adapter::Params::Zero(config);
    absl::Status status = absl::OkStatus();
    params.ForEach([&](const char* name, float* data, int64_t size) {
      if (status.ok()) status = ReadTensor(&reader, name, data, size);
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
