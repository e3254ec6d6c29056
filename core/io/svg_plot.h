// A small line-plot writer for the figures of docs/ (MCL error curves, CDFs):
// a frame, linear or log10 axes with ticks and grid, polylines and a legend,
// rendered to a self-contained SVG document. Values outside an axis's range
// are clamped to its edge; log axes need 0 < min < max.
//
// Thread-safety: a value type; Render is const.
#ifndef FLATVPR_CORE_IO_SVG_PLOT_H_
#define FLATVPR_CORE_IO_SVG_PLOT_H_

#include <string>
#include <utility>
#include <vector>

namespace flatvpr::io {

// One polyline in data coordinates.
struct PlotSeries {
  std::string colour;  // any SVG colour, e.g. "#1f77b4"
  double width = 1.0;
  double opacity = 1.0;
  std::vector<std::pair<double, double>> points;
  std::string label;  // legend entry when not empty
};

struct PlotAxis {
  double min = 0.0;
  double max = 1.0;
  bool log = false;
  std::string label;
};

class SvgPlot {
 public:
  SvgPlot(std::string title, PlotAxis x, PlotAxis y)
      : title_(std::move(title)), x_(std::move(x)), y_(std::move(y)) {}

  void Add(PlotSeries series) { series_.push_back(std::move(series)); }

  // The SVG document (720 × 440 px). Text is XML-escaped.
  std::string Render() const;

 private:
  double Px(double v) const;
  double Py(double v) const;

  std::string title_;
  PlotAxis x_, y_;
  std::vector<PlotSeries> series_;
};

}  // namespace flatvpr::io

#endif  // FLATVPR_CORE_IO_SVG_PLOT_H_
