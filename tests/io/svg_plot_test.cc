#include "core/io/svg_plot.h"

#include <gtest/gtest.h>

#include <string>

namespace flatvpr::io {
namespace {

size_t Count(const std::string& text, const std::string& what) {
  size_t n = 0;
  for (size_t at = text.find(what); at != std::string::npos; at = text.find(what, at + 1)) ++n;
  return n;
}

TEST(SvgPlot, DrawsOnePolylinePerSeriesAtTheMappedPixels) {
  SvgPlot plot("title", PlotAxis{0.0, 10.0, false, "x"}, PlotAxis{0.0, 1.0, false, "y"});
  plot.Add(PlotSeries{"red", 1.0, 1.0, {{0.0, 0.0}, {10.0, 1.0}}, "a"});
  plot.Add(PlotSeries{"blue", 1.0, 1.0, {{5.0, 0.5}}, ""});
  plot.Add(PlotSeries{"green", 1.0, 1.0, {}, "empty"});
  const std::string svg = plot.Render();
  EXPECT_EQ(svg.rfind("<svg", 0), 0u);
  EXPECT_NE(svg.find("</svg>"), std::string::npos);
  EXPECT_EQ(Count(svg, "<polyline"), 2u);  // the empty series draws nothing
  // The plot area spans x 64..704 and y 396..32 px (720 x 440, margins 64/16/32/44).
  EXPECT_NE(svg.find("points=\"64.0,396.0 704.0,32.0 \""), std::string::npos) << svg;
  EXPECT_NE(svg.find("points=\"384.0,214.0 \""), std::string::npos) << svg;
  // Legend entries: labelled series only (the empty one still gets its entry).
  EXPECT_NE(svg.find(">a</text>"), std::string::npos);
  EXPECT_NE(svg.find(">empty</text>"), std::string::npos);
}

TEST(SvgPlot, LogAxisTicksArePowersOfTenAndValuesAreClamped) {
  SvgPlot plot("t", PlotAxis{0.0, 1.0, false, "x"}, PlotAxis{0.1, 1000.0, true, "y"});
  plot.Add(PlotSeries{"k", 1.0, 1.0, {{0.0, 1e-6}, {1.0, 1e6}}, ""});
  const std::string svg = plot.Render();
  for (const char* tick : {">0.1</text>", ">1</text>", ">10</text>", ">100</text>", ">1000</text>"}) {
    EXPECT_NE(svg.find(tick), std::string::npos) << tick;
  }
  EXPECT_NE(svg.find("points=\"64.0,396.0 704.0,32.0 \""), std::string::npos) << svg;
}

TEST(SvgPlot, EscapesTextSoTheDocumentStaysWellFormed) {
  SvgPlot plot("a < b & c", PlotAxis{0.0, 1.0, false, "\"x\""}, PlotAxis{0.0, 1.0, false, "y>"});
  const std::string svg = plot.Render();
  EXPECT_NE(svg.find("a &lt; b &amp; c"), std::string::npos);
  EXPECT_NE(svg.find("&quot;x&quot;"), std::string::npos);
  EXPECT_NE(svg.find("y&gt;"), std::string::npos);
  EXPECT_EQ(svg.find("a < b"), std::string::npos);
}

}  // namespace
}  // namespace flatvpr::io
