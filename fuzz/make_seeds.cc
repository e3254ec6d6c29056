// Writes the binary seed inputs of fuzz/corpus/ (the text seeds are written by
// hand): valid NPY files for npy_fuzz, map files for map_codec_fuzz and
// adapter files for adapter_codec_fuzz, all small and made with the project's
// own encoders.
//
// Usage: make_fuzz_seeds <fuzz/corpus directory>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "core/common/float16.h"
#include "core/io/npy.h"
#include "core/learn/adapter.h"
#include "core/learn/adapter_codec.h"
#include "core/map/coded_map.h"
#include "core/map/map_codec.h"
#include "core/map/product_quantizer.h"
#include "core/map/route.h"
#include "core/map/sparse_map.h"

namespace {

using flatvpr::DescriptorMatrix;
using flatvpr::FloatStorage;
using flatvpr::Pose2;

void WriteSeed(const std::filesystem::path& dir, const std::string& name,
               const std::string& bytes) {
  std::filesystem::create_directories(dir);
  std::ofstream out(dir / name, std::ios::binary | std::ios::trunc);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  std::printf("%s (%zu bytes)\n", (dir / name).c_str(), bytes.size());
}

// The bytes of an NPY version `major`.0 file with `descr` and raw `data`.
std::string NpyBytes(int major, const std::string& descr, int rows, int cols,
                     const std::string& data) {
  const std::string dict = "{'descr': '" + descr + "', 'fortran_order': False, 'shape': (" +
                           std::to_string(rows) + ", " + std::to_string(cols) + "), }\n";
  std::string bytes = "\x93NUMPY";
  bytes.push_back(static_cast<char>(major));
  bytes.push_back('\0');
  const int length_bytes = major == 1 ? 2 : 4;
  for (int i = 0; i < length_bytes; ++i) {
    bytes.push_back(static_cast<char>((dict.size() >> (8 * i)) & 0xff));
  }
  return bytes + dict + data;
}

flatvpr::map::SparseMap SmallMap(int descriptor_dim) {
  std::vector<flatvpr::map::Anchor> anchors = {{0, Pose2{0.0, 0.0, 0.0}, 0.0},
                                               {5, Pose2{2.0, 0.5, 0.25}, 2.06},
                                               {9, Pose2{4.0, 1.0, 0.5}, 4.12}};
  DescriptorMatrix descriptors(3, descriptor_dim);
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < descriptor_dim; ++c) descriptors(r, c) = 0.125f * (r + 1) - 0.0625f * c;
  }
  absl::StatusOr<flatvpr::map::Route> polyline = flatvpr::map::Route::Create(
      {Pose2{0.0, 0.0, 0.0}, Pose2{4.0, 1.0, 0.5}}, std::vector<double>{0.0, 4.12});
  absl::StatusOr<flatvpr::map::SparseMap> map =
      flatvpr::map::SparseMap::Create(std::move(anchors), std::move(descriptors), *polyline);
  return *std::move(map);
}

// A coded map over SmallMap's polyline: knots every 1 m coded by a
// two-subspace, four-centroid PQ trained on the map's own reconstruction.
flatvpr::map::MapFileContents CodedContents(flatvpr::map::MapFileContents contents) {
  const flatvpr::map::SparseMap& source = contents.sparse_map;
  const flatvpr::map::Route& polyline = source.polyline();
  absl::StatusOr<std::vector<double>> knots = flatvpr::map::KnotArcLengths(
      polyline.start_arc_length_m(), polyline.end_arc_length_m(), 1.0);
  const DescriptorMatrix values = source.ReconstructAt(*knots);
  flatvpr::map::ProductQuantizerOptions options;
  options.num_subspaces = 2;
  options.num_centroids = 4;
  absl::StatusOr<flatvpr::map::ProductQuantizer> pq =
      flatvpr::map::ProductQuantizer::Train(values, options);
  absl::StatusOr<flatvpr::map::CodedKnots> coded = flatvpr::map::EncodeKnots(values, 1.0, *pq);
  absl::StatusOr<flatvpr::map::SparseMap> decoded =
      flatvpr::map::DecodeKnots(polyline, nullptr, *coded, *pq);
  contents.sparse_map = *std::move(decoded);
  contents.coded = flatvpr::map::CodedSection{*std::move(coded), *std::move(pq)};
  return contents;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 2) {
    std::fprintf(stderr, "usage: %s <fuzz/corpus directory>\n", argv[0]);
    return 2;
  }
  const std::filesystem::path corpus = argv[1];

  DescriptorMatrix m(2, 3);
  m << 1.0f, -2.5f, 0.0f, 3.25f, 1e-3f, -7.0f;
  WriteSeed(corpus / "npy_fuzz", "f4_2x3_v1.npy", flatvpr::io::EncodeNpyMatrix(m));
  WriteSeed(corpus / "npy_fuzz", "f4_0x4_v1.npy",
            flatvpr::io::EncodeNpyMatrix(DescriptorMatrix(0, 4)));
  const double f8[4] = {0.5, -1.0, 2.0, 1e10};
  WriteSeed(corpus / "npy_fuzz", "f8_2x2_v2.npy",
            NpyBytes(2, "<f8", 2, 2, std::string(reinterpret_cast<const char*>(f8), sizeof(f8))));
  const float f4[2] = {1.5f, -0.25f};
  WriteSeed(corpus / "npy_fuzz", "f4_1x2_v3.npy",
            NpyBytes(3, "<f4", 1, 2, std::string(reinterpret_cast<const char*>(f4), sizeof(f4))));

  flatvpr::learn::AdapterConfig config;
  config.descriptor_dim = 4;
  config.hidden_dim = 3;
  const flatvpr::learn::Adapter trained = flatvpr::learn::Adapter::Initialize(config, 7);
  flatvpr::learn::AdapterBuildInfo info32{R"({"epochs":1})", FloatStorage::kFloat32};
  flatvpr::learn::AdapterBuildInfo info16{"", FloatStorage::kFloat16};
  const std::string adapter32 = flatvpr::learn::EncodeAdapter(trained, info32);
  WriteSeed(corpus / "adapter_codec_fuzz", "trained_d4_h3_f32.adpt", adapter32);
  WriteSeed(corpus / "adapter_codec_fuzz", "trained_d4_h3_f16.adpt",
            flatvpr::learn::EncodeAdapter(trained, info16));
  WriteSeed(corpus / "adapter_codec_fuzz", "identity_d4.adpt",
            flatvpr::learn::EncodeAdapter(flatvpr::learn::Adapter::Identity(4), info32));

  flatvpr::map::MapFileContents contents{"", SmallMap(4), R"({"anchor_interval_m":2})",
                                         R"({"session":"s1"})", FloatStorage::kFloat32};
  WriteSeed(corpus / "map_codec_fuzz", "map_d4_f32.fvpr", flatvpr::map::EncodeMapFile(contents));
  contents.anchor_storage = FloatStorage::kFloat16;
  WriteSeed(corpus / "map_codec_fuzz", "map_d4_f16.fvpr", flatvpr::map::EncodeMapFile(contents));
  contents.anchor_storage = FloatStorage::kFloat32;
  contents.adapter_bytes = adapter32;
  WriteSeed(corpus / "map_codec_fuzz", "map_d4_f32_with_adapter.fvpr",
            flatvpr::map::EncodeMapFile(contents));
  contents.adapter_bytes.clear();
  contents.anchor_storage = FloatStorage::kFloat16;
  contents.metric = flatvpr::map::Metric::kCosine;
  WriteSeed(corpus / "map_codec_fuzz", "map_d4_f16_cosine.fvpr",
            flatvpr::map::EncodeMapFile(contents));
  WriteSeed(corpus / "map_codec_fuzz", "map_d4_f16_cosine_coded.fvpr",
            flatvpr::map::EncodeMapFile(CodedContents(contents)));
  return 0;
}
