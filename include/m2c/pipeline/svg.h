// A small SVG plotting helper for the reports: line plots (several named series, linear axes
// with "nice" ticks, legend) and stacked bar charts (one bar per group, segments as shares).
// Output is a complete standalone <svg> document (UTF-8 text), viewable in any browser.
#pragma once

#include <string>
#include <vector>

namespace m2c::pipeline {

struct Series {
  std::string name;
  std::vector<double> x, y;  // same length; non-finite points are skipped
};

struct PlotOptions {
  std::string title, xlabel, ylabel;
  int width = 720, height = 400;
  bool log_y = false;  // log10 y axis (points <= 0 skipped)
};

// Escapes &, <, >, " for SVG text and attributes.
std::string svg_escape(const std::string& s);
// "Nice" tick values covering [lo, hi] (about `target` of them, steps 1/2/5 x 10^k).
std::vector<double> nice_ticks(double lo, double hi, int target = 6);
// A distinct colour for index i of n (HSL wheel), "#rrggbb".
std::string palette_color(int i, int n);

// Line plot of every series. Throws m2c::Error when no series has a finite point.
std::string svg_line_plot(const std::vector<Series>& series, const PlotOptions& o);

// Stacked bars: bars[b][s] >= 0 is the size of segment s in bar b (normalised per bar to shares
// when `normalise`); bar_labels.size() == bars.size(); segment_labels name the segments (legend
// shows at most 20 of them, the rest by colour only).
std::string svg_stacked_bars(const std::vector<std::string>& bar_labels,
                             const std::vector<std::vector<double>>& bars,
                             const std::vector<std::string>& segment_labels, bool normalise,
                             const PlotOptions& o);

}  // namespace m2c::pipeline
