// Tables, mean ± std, number formatting and stage markers for the pipeline reports.
#include "m2c/pipeline/report.h"

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <sstream>

#include "m2c/base/error.h"
#include "m2c/io/file.h"

namespace m2c::pipeline {
namespace fs = std::filesystem;

std::string markdown_table(const std::vector<std::string>& header, const Table& rows) {
  std::ostringstream os;
  os << "|";
  for (const auto& h : header) os << " " << h << " |";
  os << "\n|";
  for (size_t i = 0; i < header.size(); ++i) os << (i == 0 ? "---|" : "---:|");
  os << "\n";
  for (const auto& r : rows) {
    M2C_CHECK(r.size() == header.size(), "markdown_table: a row has ", r.size(), " cells, header has ",
              header.size());
    os << "|";
    for (const auto& c : r) os << " " << c << " |";
    os << "\n";
  }
  return os.str();
}

std::string csv_table(const std::vector<std::string>& header, const Table& rows) {
  auto cell = [](const std::string& c) {
    if (c.find_first_of(",\"\n") == std::string::npos) return c;
    std::string q = "\"";
    for (char ch : c) q += ch == '"' ? std::string("\"\"") : std::string(1, ch);
    return q + "\"";
  };
  std::ostringstream os;
  auto line = [&](const std::vector<std::string>& r) {
    for (size_t i = 0; i < r.size(); ++i) os << (i ? "," : "") << cell(r[i]);
    os << "\n";
  };
  line(header);
  for (const auto& r : rows) {
    M2C_CHECK(r.size() == header.size(), "csv_table: a row has ", r.size(), " cells, header has ", header.size());
    line(r);
  }
  return os.str();
}

MeanStd mean_std(const std::vector<double>& v) {
  MeanStd m;
  double s = 0;
  for (double x : v)
    if (std::isfinite(x)) {
      s += x;
      ++m.n;
    }
  if (m.n == 0) return {NAN, NAN, 0};
  m.mean = s / m.n;
  double ss = 0;
  for (double x : v)
    if (std::isfinite(x)) ss += (x - m.mean) * (x - m.mean);
  m.std = m.n > 1 ? std::sqrt(ss / (m.n - 1)) : 0.0;
  return m;
}

std::string fmt(double v, int prec) {
  if (!std::isfinite(v)) return "-";
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*f", prec, v);
  return buf;
}

std::string fmt_mean_std(const MeanStd& m, int prec) {
  if (m.n == 0) return "-";
  if (m.n == 1) return fmt(m.mean, prec);
  return fmt(m.mean, prec) + " ± " + fmt(m.std, prec);
}

io::Json metric_set_json(const MetricSet& m) {
  io::Json j = {{"fid_k", m.fid_k}, {"fid_g", m.fid_g}, {"div_k", m.div_k}, {"div_g", m.div_g}};
  if (m.bas) j["bas"] = *m.bas;
  if (m.constant_gt_geometric >= 0) j["constant_gt_geometric"] = m.constant_gt_geometric;
  return j;
}

MetricSet metric_set_from_json(const io::Json& j) {
  MetricSet m;
  for (const char* k : {"fid_k", "fid_g", "div_k", "div_g"})
    M2C_CHECK(j.is_object() && j.contains(k) && j[k].is_number(), "metrics JSON: missing number '", k, "'");
  m.fid_k = j["fid_k"].get<double>();
  m.fid_g = j["fid_g"].get<double>();
  m.div_k = j["div_k"].get<double>();
  m.div_g = j["div_g"].get<double>();
  if (j.contains("bas") && j["bas"].is_number()) m.bas = j["bas"].get<double>();
  if (j.contains("constant_gt_geometric") && j["constant_gt_geometric"].is_number_integer())
    m.constant_gt_geometric = j["constant_gt_geometric"].get<int>();
  return m;
}

std::string digest(const std::string& s) {
  uint64_t h = 14695981039346656037ull;
  for (unsigned char c : s) {
    h ^= c;
    h *= 1099511628211ull;
  }
  char buf[20];
  std::snprintf(buf, sizeof buf, "%016llx", static_cast<unsigned long long>(h));
  return buf;
}

bool stage_done(const std::string& marker_path, const std::string& key,
                const std::vector<std::string>& outputs) {
  if (!io::file_exists(marker_path)) return false;
  io::Json j;
  try {
    j = io::parse_json_text(io::read_text_file(marker_path), marker_path);
  } catch (const Error&) {
    return false;
  }
  if (!j.is_object() || !j.contains("key") || j["key"] != key || !j.contains("outputs")) return false;
  const io::Json& o = j["outputs"];
  if (!o.is_object() || o.size() != outputs.size()) return false;
  for (const auto& p : outputs) {
    if (!o.contains(p)) return false;
    std::error_code ec;
    const auto sz = fs::file_size(p, ec);
    if (ec || !o[p].is_number_unsigned() || o[p].get<uint64_t>() != sz) return false;
  }
  return true;
}

void mark_stage_done(const std::string& marker_path, const std::string& key,
                     const std::vector<std::string>& outputs) {
  io::Json o = io::Json::object();
  for (const auto& p : outputs) {
    std::error_code ec;
    const auto sz = fs::file_size(p, ec);
    M2C_CHECK(!ec, "stage marker '", marker_path, "': output '", p, "' is missing");
    o[p] = static_cast<uint64_t>(sz);
  }
  const fs::path mp(marker_path);
  if (mp.has_parent_path()) io::make_dirs(mp.parent_path().string());
  io::atomic_write_text(marker_path, io::Json{{"key", key}, {"outputs", o}}.dump(1) + "\n");
}

}  // namespace m2c::pipeline
