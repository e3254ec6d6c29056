#include "core/io/pose_graph_io.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <map>
#include <optional>
#include <utility>

#include "absl/strings/ascii.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "core/common/status_macros.h"
#include "core/io/binary_file.h"
#include "core/io/csv.h"

namespace flatvpr::io {
namespace {

using InformationIndex = std::array<std::pair<int, int>, 6>;

// The two text formats differ only in their tags, the order of the six
// information entries, and FIX lines.
struct GraphFormat {
  absl::string_view format_name;
  absl::string_view vertex_tag;
  absl::string_view edge_tag;
  InformationIndex information_order;
  bool has_fix;
};

constexpr GraphFormat kG2oFormat{
    "g2o", "VERTEX_SE2", "EDGE_SE2", {{{0, 0}, {0, 1}, {0, 2}, {1, 1}, {1, 2}, {2, 2}}}, true};
constexpr GraphFormat kToroFormat{
    "TORO", "VERTEX2", "EDGE2", {{{0, 0}, {0, 1}, {1, 1}, {2, 2}, {0, 2}, {1, 2}}}, false};

struct RawEdge {
  int64_t from_id = 0;
  int64_t to_id = 0;
  Pose2 measurement;
  Eigen::Matrix3d information;
  size_t line_number = 0;
};

class LineError {
 public:
  LineError(const GraphFormat& format, absl::string_view name, size_t line_number)
      : format_(format), name_(name), line_number_(line_number) {}
  absl::Status operator()(absl::string_view what) const {
    return absl::InvalidArgumentError(
        absl::StrCat(format_.format_name, " file '", name_, "' line ", line_number_, ": ", what));
  }

 private:
  const GraphFormat& format_;
  absl::string_view name_;
  size_t line_number_;
};

absl::Status ParseId(absl::string_view field, const LineError& error, int64_t* id) {
  if (!absl::SimpleAtoi(field, id)) {
    return error(absl::StrCat("'", field, "' is not an integer id"));
  }
  return absl::OkStatus();
}

absl::Status ParseNumbers(const std::vector<absl::string_view>& fields, size_t first,
                          const LineError& error, double* out) {
  for (size_t i = first; i < fields.size(); ++i) {
    double value = 0.0;
    if (!internal::ParseDouble(fields[i], &value)) {
      return error(absl::StrCat("field ", i + 1, " '", fields[i], "' is not a number"));
    }
    if (!std::isfinite(value)) {
      return error(absl::StrCat("field ", i + 1, " '", fields[i], "' is not finite"));
    }
    out[i - first] = value;
  }
  return absl::OkStatus();
}

absl::StatusOr<pgo::PoseGraph> ParseGraph(const GraphFormat& format, absl::string_view text,
                                          absl::string_view name) {
  std::map<int64_t, Pose2> vertices;
  std::vector<RawEdge> edges;
  std::vector<std::pair<int64_t, size_t>> fixed_ids;  // id, line
  const std::vector<absl::string_view> lines = internal::SplitLines(text);
  for (size_t i = 0; i < lines.size(); ++i) {
    const absl::string_view line = absl::StripAsciiWhitespace(lines[i]);
    if (line.empty() || line.front() == '#') continue;
    const LineError error(format, name, i + 1);
    const std::vector<absl::string_view> fields =
        absl::StrSplit(line, absl::ByAnyChar(" \t"), absl::SkipEmpty());
    const absl::string_view tag = fields[0];
    if (tag == format.vertex_tag) {
      if (fields.size() != 5) {
        return error(absl::StrCat(tag, " needs 4 fields (id x y theta), got ", fields.size() - 1));
      }
      int64_t id = 0;
      FLATVPR_RETURN_IF_ERROR(ParseId(fields[1], error, &id));
      double values[3];
      FLATVPR_RETURN_IF_ERROR(ParseNumbers(fields, 2, error, values));
      if (!vertices.emplace(id, Pose2{values[0], values[1], values[2]}).second) {
        return error(absl::StrCat("duplicate vertex id ", id));
      }
    } else if (tag == format.edge_tag) {
      if (fields.size() != 12) {
        return error(absl::StrCat(tag,
                                  " needs 11 fields (from to dx dy dtheta and 6 information "
                                  "entries), got ",
                                  fields.size() - 1));
      }
      RawEdge edge;
      edge.line_number = i + 1;
      FLATVPR_RETURN_IF_ERROR(ParseId(fields[1], error, &edge.from_id));
      FLATVPR_RETURN_IF_ERROR(ParseId(fields[2], error, &edge.to_id));
      if (edge.from_id == edge.to_id) {
        return error(absl::StrCat("edge joins vertex ", edge.from_id, " to itself"));
      }
      double values[9];
      FLATVPR_RETURN_IF_ERROR(ParseNumbers(fields, 3, error, values));
      edge.measurement = Pose2{values[0], values[1], values[2]};
      for (int k = 0; k < 6; ++k) {
        const auto [row, col] = format.information_order[k];
        edge.information(row, col) = values[3 + k];
        edge.information(col, row) = values[3 + k];
      }
      edges.push_back(edge);
    } else if (format.has_fix && tag == "FIX") {
      if (fields.size() < 2) return error("FIX needs at least one vertex id");
      for (size_t k = 1; k < fields.size(); ++k) {
        int64_t id = 0;
        FLATVPR_RETURN_IF_ERROR(ParseId(fields[k], error, &id));
        fixed_ids.emplace_back(id, i + 1);
      }
    } else {
      return error(absl::StrCat("unsupported tag '", tag, "' (a 2-D pose graph has only ",
                                format.vertex_tag, ", ", format.edge_tag,
                                format.has_fix ? " and FIX" : "", ")"));
    }
  }

  pgo::PoseGraph graph;
  graph.poses_initialized = !vertices.empty();
  std::map<int64_t, int> index_of;
  if (graph.poses_initialized) {
    for (const auto& [id, pose] : vertices) {
      index_of.emplace(id, static_cast<int>(graph.node_ids.size()));
      graph.node_ids.push_back(id);
      graph.poses.push_back(pose);
    }
  } else {
    for (const RawEdge& edge : edges) {
      index_of.emplace(edge.from_id, 0);
      index_of.emplace(edge.to_id, 0);
    }
    for (auto& [id, index] : index_of) {
      index = static_cast<int>(graph.node_ids.size());
      graph.node_ids.push_back(id);
    }
    graph.poses.assign(graph.node_ids.size(), Pose2{});
  }
  if (graph.node_ids.empty()) {
    return absl::InvalidArgumentError(
        absl::StrCat(format.format_name, " file '", name, "': no vertices and no edges"));
  }
  graph.edges.reserve(edges.size());
  for (const RawEdge& edge : edges) {
    const auto from = index_of.find(edge.from_id);
    const auto to = index_of.find(edge.to_id);
    if (from == index_of.end() || to == index_of.end()) {
      const int64_t missing = from == index_of.end() ? edge.from_id : edge.to_id;
      return LineError(format, name, edge.line_number)(absl::StrCat(
          "edge refers to vertex ", missing, ", which has no ", format.vertex_tag, " line"));
    }
    graph.edges.push_back(pgo::PoseGraphEdge{from->second, to->second, edge.measurement,
                                             edge.information,
                                             pgo::ClassifyEdge(from->second, to->second)});
  }
  for (const auto& [id, line_number] : fixed_ids) {
    const auto node = index_of.find(id);
    if (node == index_of.end()) {
      return LineError(format, name, line_number)(
          absl::StrCat("FIX names vertex ", id, ", which is not in the graph"));
    }
    graph.fixed_nodes.push_back(node->second);
  }
  return graph;
}

std::string FormatGraph(const GraphFormat& format, const pgo::PoseGraph& graph) {
  auto id_of = [&graph](int index) {
    return graph.node_ids.empty() ? static_cast<int64_t>(index) : graph.node_ids[index];
  };
  std::string out;
  auto append_numbers = [&out](std::initializer_list<double> values) {
    for (double value : values) {
      out.push_back(' ');
      internal::AppendDouble(value, &out);
    }
  };
  if (graph.poses_initialized) {
    for (int i = 0; i < graph.num_nodes(); ++i) {
      const Pose2& pose = graph.poses[i];
      absl::StrAppend(&out, format.vertex_tag, " ", id_of(i));
      append_numbers({pose.x_m, pose.y_m, pose.theta_rad});
      out.push_back('\n');
    }
  }
  if (format.has_fix && !graph.fixed_nodes.empty()) {
    out.append("FIX");
    for (int node : graph.fixed_nodes) absl::StrAppend(&out, " ", id_of(node));
    out.push_back('\n');
  }
  for (const pgo::PoseGraphEdge& edge : graph.edges) {
    absl::StrAppend(&out, format.edge_tag, " ", id_of(edge.from), " ", id_of(edge.to));
    append_numbers({edge.measurement.x_m, edge.measurement.y_m, edge.measurement.theta_rad});
    for (const auto& [row, col] : format.information_order) {
      append_numbers({edge.information(row, col)});
    }
    out.push_back('\n');
  }
  return out;
}

}  // namespace

absl::StatusOr<pgo::PoseGraph> ParseG2o(absl::string_view text, absl::string_view name) {
  return ParseGraph(kG2oFormat, text, name);
}
std::string FormatG2o(const pgo::PoseGraph& graph) { return FormatGraph(kG2oFormat, graph); }
absl::StatusOr<pgo::PoseGraph> ParseToro(absl::string_view text, absl::string_view name) {
  return ParseGraph(kToroFormat, text, name);
}
std::string FormatToro(const pgo::PoseGraph& graph) { return FormatGraph(kToroFormat, graph); }

absl::StatusOr<pgo::PoseGraph> ReadG2o(const std::string& path) {
  FLATVPR_ASSIGN_OR_RETURN(const std::string text, ReadFileBytes(path));
  return ParseG2o(text, path);
}
absl::Status WriteG2o(const std::string& path, const pgo::PoseGraph& graph) {
  return WriteFileBytesAtomic(path, FormatG2o(graph));
}
absl::StatusOr<pgo::PoseGraph> ReadToro(const std::string& path) {
  FLATVPR_ASSIGN_OR_RETURN(const std::string text, ReadFileBytes(path));
  return ParseToro(text, path);
}
absl::Status WriteToro(const std::string& path, const pgo::PoseGraph& graph) {
  return WriteFileBytesAtomic(path, FormatToro(graph));
}

std::string FormatTumTrajectory(const std::vector<double>& timestamps_s,
                                const std::vector<Pose2>& poses) {
  std::string out;
  for (size_t i = 0; i < poses.size(); ++i) {
    const double timestamp_s = timestamps_s.empty() ? static_cast<double>(i) : timestamps_s[i];
    const Pose2& pose = poses[i];
    const double half = 0.5 * pose.theta_rad;
    for (double value : {timestamp_s, pose.x_m, pose.y_m, 0.0, 0.0, 0.0, std::sin(half)}) {
      internal::AppendDouble(value, &out);
      out.push_back(' ');
    }
    internal::AppendDouble(std::cos(half), &out);
    out.push_back('\n');
  }
  return out;
}

absl::Status WriteTumTrajectory(const std::string& path, const std::vector<double>& timestamps_s,
                                const std::vector<Pose2>& poses) {
  if (!timestamps_s.empty() && timestamps_s.size() != poses.size()) {
    return absl::InvalidArgumentError(absl::StrCat("TUM trajectory '", path,
                                                   "': ", timestamps_s.size(), " timestamps for ",
                                                   poses.size(), " poses"));
  }
  return WriteFileBytesAtomic(path, FormatTumTrajectory(timestamps_s, poses));
}

}  // namespace flatvpr::io
