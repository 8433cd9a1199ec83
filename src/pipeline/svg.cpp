// The SVG plotting helper (line plots, stacked bars) of the pipeline reports.
#include "m2c/pipeline/svg.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <sstream>

#include "m2c/base/error.h"

namespace m2c::pipeline {
namespace {

std::string num(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.2f", v);
  return buf;
}

std::string tick_label(double v) {
  char buf[32];
  if (v != 0 && (std::fabs(v) >= 1e5 || std::fabs(v) < 1e-3)) {
    std::snprintf(buf, sizeof buf, "%.1e", v);
  } else {
    std::snprintf(buf, sizeof buf, "%g", std::fabs(v) < 1e-12 ? 0.0 : v);
  }
  return buf;
}

std::string log_tick_label(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.3g", v);
  return buf;
}

void header(std::ostringstream& os, const PlotOptions& o) {
  os << "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"" << o.width << "\" height=\"" << o.height
     << "\" viewBox=\"0 0 " << o.width << " " << o.height << "\" font-family=\"sans-serif\" font-size=\"12\">\n"
     << "<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n";
  if (!o.title.empty())
    os << "<text x=\"" << o.width / 2 << "\" y=\"18\" text-anchor=\"middle\" font-size=\"14\">"
       << svg_escape(o.title) << "</text>\n";
}

}  // namespace

std::string svg_escape(const std::string& s) {
  std::string r;
  for (char c : s) {
    switch (c) {
      case '&': r += "&amp;"; break;
      case '<': r += "&lt;"; break;
      case '>': r += "&gt;"; break;
      case '"': r += "&quot;"; break;
      default: r += c;
    }
  }
  return r;
}

std::vector<double> nice_ticks(double lo, double hi, int target) {
  M2C_CHECK(std::isfinite(lo) && std::isfinite(hi) && target >= 1, "nice_ticks: bad range ", lo, "..", hi);
  if (hi < lo) std::swap(lo, hi);
  if (hi - lo < 1e-300) {
    const double pad = std::fabs(lo) > 0 ? std::fabs(lo) * 0.1 : 1.0;
    lo -= pad;
    hi += pad;
  }
  const double raw = (hi - lo) / target;
  const double mag = std::pow(10.0, std::floor(std::log10(raw)));
  double step = mag;
  for (double m : {1.0, 2.0, 5.0, 10.0}) {
    step = m * mag;
    if (step >= raw) break;
  }
  std::vector<double> t;
  const double first = std::floor(lo / step) * step;
  for (double v = first; v <= hi + step * 0.5 + 1e-12 * step; v += step) t.push_back(v);
  if (t.back() < hi) t.push_back(t.back() + step);
  return t;
}

std::string palette_color(int i, int n) {
  n = std::max(n, 1);
  // Golden-angle hue walk with alternating lightness keeps neighbours distinct for large n.
  const double h = std::fmod(i * 137.508, 360.0) / 60.0;
  const double s = 0.65, l = (i % 2 == 0) ? 0.45 : 0.62;
  const double c = (1 - std::fabs(2 * l - 1)) * s, x = c * (1 - std::fabs(std::fmod(h, 2.0) - 1));
  double r = 0, g = 0, b = 0;
  if (h < 1) { r = c; g = x; } else if (h < 2) { r = x; g = c; } else if (h < 3) { g = c; b = x; }
  else if (h < 4) { g = x; b = c; } else if (h < 5) { r = x; b = c; } else { r = c; b = x; }
  const double m = l - c / 2;
  char buf[8];
  std::snprintf(buf, sizeof buf, "#%02x%02x%02x", static_cast<int>(std::lround((r + m) * 255)),
                static_cast<int>(std::lround((g + m) * 255)), static_cast<int>(std::lround((b + m) * 255)));
  return buf;
}

std::string svg_line_plot(const std::vector<Series>& series, const PlotOptions& o) {
  double x0 = INFINITY, x1 = -INFINITY, y0 = INFINITY, y1 = -INFINITY;
  auto ty = [&](double y) { return o.log_y ? std::log10(y) : y; };
  auto ok = [&](double x, double y) { return std::isfinite(x) && std::isfinite(y) && (!o.log_y || y > 0); };
  for (const auto& s : series) {
    M2C_CHECK(s.x.size() == s.y.size(), "svg_line_plot: series '", s.name, "' has ", s.x.size(),
              " x values but ", s.y.size(), " y values");
    for (size_t i = 0; i < s.x.size(); ++i) {
      if (!ok(s.x[i], s.y[i])) continue;
      x0 = std::min(x0, s.x[i]);
      x1 = std::max(x1, s.x[i]);
      y0 = std::min(y0, ty(s.y[i]));
      y1 = std::max(y1, ty(s.y[i]));
    }
  }
  M2C_CHECK(std::isfinite(x0), "svg_line_plot '", o.title, "': no finite point in ", series.size(), " series");
  const std::vector<double> xt = nice_ticks(x0, x1), yt = nice_ticks(y0, y1);
  x0 = xt.front(); x1 = xt.back(); y0 = yt.front(); y1 = yt.back();
  const double L = 70, R = o.width - 170.0, T = 30, B = o.height - 45.0;
  auto px = [&](double x) { return L + (x - x0) / (x1 - x0) * (R - L); };
  auto py = [&](double y) { return B - (ty(y) - y0) / (y1 - y0) * (B - T); };
  auto pyt = [&](double t) { return B - (t - y0) / (y1 - y0) * (B - T); };
  std::ostringstream os;
  header(os, o);
  os << "<g stroke=\"#ddd\">\n";
  for (double t : xt) os << "<line x1=\"" << num(px(t)) << "\" y1=\"" << T << "\" x2=\"" << num(px(t)) << "\" y2=\"" << B << "\"/>\n";
  for (double t : yt) os << "<line x1=\"" << L << "\" y1=\"" << num(pyt(t)) << "\" x2=\"" << R << "\" y2=\"" << num(pyt(t)) << "\"/>\n";
  os << "</g>\n<rect x=\"" << L << "\" y=\"" << T << "\" width=\"" << R - L << "\" height=\"" << B - T
     << "\" fill=\"none\" stroke=\"black\"/>\n";
  for (double t : xt)
    os << "<text x=\"" << num(px(t)) << "\" y=\"" << B + 15 << "\" text-anchor=\"middle\">" << tick_label(t) << "</text>\n";
  for (double t : yt)
    os << "<text x=\"" << L - 5 << "\" y=\"" << num(pyt(t) + 4) << "\" text-anchor=\"end\">"
       << (o.log_y ? log_tick_label(std::pow(10.0, t)) : tick_label(t)) << "</text>\n";
  os << "<text x=\"" << (L + R) / 2 << "\" y=\"" << o.height - 8 << "\" text-anchor=\"middle\">" << svg_escape(o.xlabel) << "</text>\n"
     << "<text x=\"14\" y=\"" << (T + B) / 2 << "\" text-anchor=\"middle\" transform=\"rotate(-90 14 " << (T + B) / 2
     << ")\">" << svg_escape(o.ylabel) << (o.log_y ? " (log)" : "") << "</text>\n";
  const int n = static_cast<int>(series.size());
  for (int k = 0; k < n; ++k) {
    const auto& s = series[static_cast<size_t>(k)];
    const std::string col = palette_color(k, n);
    os << "<polyline class=\"series\" fill=\"none\" stroke=\"" << col << "\" stroke-width=\"1.5\" points=\"";
    int pts = 0;
    for (size_t i = 0; i < s.x.size(); ++i) {
      if (!ok(s.x[i], s.y[i])) continue;
      os << (pts++ ? " " : "") << num(px(s.x[i])) << "," << num(py(s.y[i]));
    }
    os << "\"/>\n";
    if (pts == 1)  // a single point: draw a marker so it is visible
      for (size_t i = 0; i < s.x.size(); ++i)
        if (ok(s.x[i], s.y[i]))
          os << "<circle cx=\"" << num(px(s.x[i])) << "\" cy=\"" << num(py(s.y[i])) << "\" r=\"3\" fill=\"" << col << "\"/>\n";
    const double ly = T + 10 + 16.0 * k;
    os << "<line x1=\"" << R + 10 << "\" y1=\"" << ly << "\" x2=\"" << R + 30 << "\" y2=\"" << ly << "\" stroke=\""
       << col << "\" stroke-width=\"2\"/><text x=\"" << R + 35 << "\" y=\"" << ly + 4 << "\">" << svg_escape(s.name)
       << "</text>\n";
  }
  os << "</svg>\n";
  return os.str();
}

std::string svg_stacked_bars(const std::vector<std::string>& bar_labels,
                             const std::vector<std::vector<double>>& bars,
                             const std::vector<std::string>& segment_labels, bool normalise,
                             const PlotOptions& o) {
  M2C_CHECK(!bars.empty() && bar_labels.size() == bars.size(), "svg_stacked_bars: ", bar_labels.size(),
            " labels for ", bars.size(), " bars");
  const size_t ns = segment_labels.size();
  double top = 0;
  std::vector<double> totals;
  for (const auto& b : bars) {
    M2C_CHECK(b.size() == ns, "svg_stacked_bars: a bar has ", b.size(), " segments, expected ", ns);
    double t = 0;
    for (double v : b) {
      M2C_CHECK(std::isfinite(v) && v >= 0, "svg_stacked_bars: segment value ", v, " is not finite and >= 0");
      t += v;
    }
    totals.push_back(t);
    top = std::max(top, normalise ? 1.0 : t);
  }
  if (top <= 0) top = 1;
  const std::vector<double> yt = nice_ticks(0, top, 5);
  const double y1 = yt.back();
  const double L = 60, R = o.width - 150.0, T = 30, B = o.height - 45.0;
  const double slot = (R - L) / static_cast<double>(bars.size()), bw = slot * 0.7;
  std::ostringstream os;
  header(os, o);
  for (double t : yt) {
    const double y = B - t / y1 * (B - T);
    os << "<line x1=\"" << L << "\" y1=\"" << num(y) << "\" x2=\"" << R << "\" y2=\"" << num(y)
       << "\" stroke=\"#ddd\"/><text x=\"" << L - 5 << "\" y=\"" << num(y + 4) << "\" text-anchor=\"end\">"
       << tick_label(t) << "</text>\n";
  }
  for (size_t b = 0; b < bars.size(); ++b) {
    const double x = L + slot * static_cast<double>(b) + (slot - bw) / 2;
    double acc = 0;
    for (size_t s = 0; s < ns; ++s) {
      double v = bars[b][s];
      if (normalise) v = totals[b] > 0 ? v / totals[b] : 0;
      if (v <= 0) continue;
      const double ya = B - acc / y1 * (B - T), yb = B - (acc + v) / y1 * (B - T);
      os << "<rect class=\"seg\" x=\"" << num(x) << "\" y=\"" << num(yb) << "\" width=\"" << num(bw) << "\" height=\""
         << num(ya - yb) << "\" fill=\"" << palette_color(static_cast<int>(s), static_cast<int>(ns)) << "\"><title>"
         << svg_escape(bar_labels[b]) << " " << svg_escape(segment_labels[s]) << ": " << tick_label(v) << "</title></rect>\n";
      acc += v;
    }
    os << "<text x=\"" << num(x + bw / 2) << "\" y=\"" << B + 15 << "\" text-anchor=\"middle\">"
       << svg_escape(bar_labels[b]) << "</text>\n";
  }
  os << "<rect x=\"" << L << "\" y=\"" << T << "\" width=\"" << R - L << "\" height=\"" << B - T
     << "\" fill=\"none\" stroke=\"black\"/>\n"
     << "<text x=\"" << (L + R) / 2 << "\" y=\"" << o.height - 8 << "\" text-anchor=\"middle\">" << svg_escape(o.xlabel) << "</text>\n"
     << "<text x=\"14\" y=\"" << (T + B) / 2 << "\" text-anchor=\"middle\" transform=\"rotate(-90 14 " << (T + B) / 2
     << ")\">" << svg_escape(o.ylabel) << "</text>\n";
  const size_t shown = std::min<size_t>(ns, 20);
  for (size_t s = 0; s < shown; ++s) {
    const double ly = T + 8 + 14.0 * static_cast<double>(s);
    os << "<rect x=\"" << R + 10 << "\" y=\"" << ly - 8 << "\" width=\"10\" height=\"10\" fill=\""
       << palette_color(static_cast<int>(s), static_cast<int>(ns)) << "\"/><text x=\"" << R + 25 << "\" y=\"" << ly + 1
       << "\">" << svg_escape(segment_labels[s]) << "</text>\n";
  }
  if (ns > shown)
    os << "<text x=\"" << R + 10 << "\" y=\"" << T + 8 + 14.0 * static_cast<double>(shown) << "\">(+" << ns - shown
       << " more)</text>\n";
  os << "</svg>\n";
  return os.str();
}

}  // namespace m2c::pipeline
