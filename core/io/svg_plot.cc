#include "core/io/svg_plot.h"

#include <algorithm>
#include <cmath>
#include <sstream>
#include <string>
#include <vector>

#include "absl/strings/str_format.h"

namespace flatvpr::io {
namespace {

constexpr int kWidth = 720, kHeight = 440;
constexpr int kLeft = 64, kRight = 16, kTop = 32, kBottom = 44;

// Position of v along the axis, in [0, 1].
double Fraction(const PlotAxis& a, double v) {
  v = std::clamp(v, a.min, a.max);
  if (a.log) return (std::log10(v) - std::log10(a.min)) / (std::log10(a.max) - std::log10(a.min));
  return (v - a.min) / (a.max - a.min);
}

// Powers of ten on a log axis; 1-2-5 steps giving about six ticks on a linear one.
std::vector<double> Ticks(const PlotAxis& a) {
  std::vector<double> ticks;
  if (!(a.max > a.min)) return ticks;
  if (a.log) {
    for (double v = std::pow(10.0, std::ceil(std::log10(a.min))); v <= a.max * 1.0001; v *= 10.0) {
      ticks.push_back(v);
    }
    return ticks;
  }
  const double raw = (a.max - a.min) / 6.0;
  const double magnitude = std::pow(10.0, std::floor(std::log10(raw)));
  double step = 10.0 * magnitude;
  for (const double m : {1.0, 2.0, 5.0}) {
    if (m * magnitude >= raw) {
      step = m * magnitude;
      break;
    }
  }
  for (double v = std::ceil(a.min / step) * step; v <= a.max + 1e-9; v += step) {
    ticks.push_back(v);
  }
  return ticks;
}

std::string TickLabel(double v) {
  if (std::fabs(v) >= 1.0 || v == 0.0) return absl::StrFormat("%g", v);
  return absl::StrFormat("%.2g", v);
}

std::string Escaped(const std::string& text) {
  std::string out;
  for (const char c : text) {
    switch (c) {
      case '<': out += "&lt;"; break;
      case '>': out += "&gt;"; break;
      case '&': out += "&amp;"; break;
      case '"': out += "&quot;"; break;
      default: out += c;
    }
  }
  return out;
}

}  // namespace

double SvgPlot::Px(double v) const { return kLeft + Fraction(x_, v) * (kWidth - kLeft - kRight); }
double SvgPlot::Py(double v) const {
  return kHeight - kBottom - Fraction(y_, v) * (kHeight - kTop - kBottom);
}

std::string SvgPlot::Render() const {
  std::ostringstream svg;
  svg << absl::StrFormat(
      "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"%d\" height=\"%d\" "
      "font-family=\"sans-serif\" font-size=\"12\">\n<rect width=\"100%%\" height=\"100%%\" "
      "fill=\"white\"/>\n",
      kWidth, kHeight);
  svg << absl::StrFormat(
      "<text x=\"%d\" y=\"20\" text-anchor=\"middle\" font-size=\"14\">%s</text>\n", kWidth / 2,
      Escaped(title_));
  for (const double v : Ticks(x_)) {
    const double px = Px(v);
    svg << absl::StrFormat(
        "<line x1=\"%.1f\" y1=\"%d\" x2=\"%.1f\" y2=\"%d\" stroke=\"#ddd\"/>"
        "<text x=\"%.1f\" y=\"%d\" text-anchor=\"middle\">%s</text>\n",
        px, kTop, px, kHeight - kBottom, px, kHeight - kBottom + 16, TickLabel(v));
  }
  for (const double v : Ticks(y_)) {
    const double py = Py(v);
    svg << absl::StrFormat(
        "<line x1=\"%d\" y1=\"%.1f\" x2=\"%d\" y2=\"%.1f\" stroke=\"#ddd\"/>"
        "<text x=\"%d\" y=\"%.1f\" text-anchor=\"end\">%s</text>\n",
        kLeft, py, kWidth - kRight, py, kLeft - 6, py + 4, TickLabel(v));
  }
  svg << absl::StrFormat(
      "<rect x=\"%d\" y=\"%d\" width=\"%d\" height=\"%d\" fill=\"none\" stroke=\"black\"/>\n",
      kLeft, kTop, kWidth - kLeft - kRight, kHeight - kTop - kBottom);
  svg << absl::StrFormat("<text x=\"%d\" y=\"%d\" text-anchor=\"middle\">%s</text>\n",
                         (kLeft + kWidth - kRight) / 2, kHeight - 8, Escaped(x_.label));
  svg << absl::StrFormat(
      "<text x=\"16\" y=\"%d\" text-anchor=\"middle\" transform=\"rotate(-90 16 %d)\">%s</text>\n",
      (kTop + kHeight - kBottom) / 2, (kTop + kHeight - kBottom) / 2, Escaped(y_.label));
  for (const PlotSeries& s : series_) {
    if (s.points.empty()) continue;
    svg << absl::StrFormat(
        "<polyline fill=\"none\" stroke=\"%s\" stroke-width=\"%.1f\" stroke-opacity=\"%.2f\" "
        "points=\"",
        Escaped(s.colour), s.width, s.opacity);
    for (const auto& [x, y] : s.points) svg << absl::StrFormat("%.1f,%.1f ", Px(x), Py(y));
    svg << "\"/>\n";
  }
  int legend_row = 0;
  for (const PlotSeries& s : series_) {
    if (s.label.empty()) continue;
    const int y = kTop + 16 + 18 * legend_row++;
    svg << absl::StrFormat(
        "<line x1=\"%d\" y1=\"%d\" x2=\"%d\" y2=\"%d\" stroke=\"%s\" stroke-width=\"3\"/>"
        "<text x=\"%d\" y=\"%d\">%s</text>\n",
        kWidth - kRight - 200, y, kWidth - kRight - 175, y, Escaped(s.colour),
        kWidth - kRight - 168, y + 4, Escaped(s.label));
  }
  svg << "</svg>\n";
  return svg.str();
}

}  // namespace flatvpr::io
