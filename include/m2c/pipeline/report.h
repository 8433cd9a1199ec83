// Report building blocks of the pipeline: markdown / CSV tables, mean ± std over seeds, number
// formatting, and the stage markers that make `m2c demo` / `m2c ablate` resumable.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "m2c/io/config.h"

namespace m2c::pipeline {

using Table = std::vector<std::vector<std::string>>;  // rows of cells

// A GitHub-markdown table; every row must have header.size() cells.
std::string markdown_table(const std::vector<std::string>& header, const Table& rows);
// RFC 4180 CSV (cells with , " or newline are quoted, " doubled); "\n" line ends.
std::string csv_table(const std::vector<std::string>& header, const Table& rows);

struct MeanStd {
  double mean = 0, std = 0;  // std with ddof 1 (sample std over seeds); 0 for n == 1
  int n = 0;
};
// Non-finite values are skipped; n == 0 gives mean = std = NaN.
MeanStd mean_std(const std::vector<double>& v);
// "%.<prec>f"; "-" for NaN / inf.
std::string fmt(double v, int prec = 2);
// "m ± s" (only "m" when n == 1); "-" when n == 0.
std::string fmt_mean_std(const MeanStd& m, int prec = 2);

// The five metrics of one evaluated set.
struct MetricSet {
  double fid_k = 0, fid_g = 0, div_k = 0, div_g = 0;
  std::optional<double> bas;
  int constant_gt_geometric = -1;  // geometric GT features with std 0 (-1: not recorded)
};
io::Json metric_set_json(const MetricSet& m);
MetricSet metric_set_from_json(const io::Json& j);  // throws naming a missing key

// ---- stage markers ----
// A stage is done when its marker file holds the same key (a digest of what the stage depends
// on, e.g. its resolved config) and every listed output exists with the size recorded when the
// stage finished. Anything else (missing, other key, an output missing or changed size, a
// corrupt marker) means "run it again".
bool stage_done(const std::string& marker_path, const std::string& key,
                const std::vector<std::string>& outputs);
// Records the stage as done (atomic write). Throws if an output is missing.
void mark_stage_done(const std::string& marker_path, const std::string& key,
                     const std::vector<std::string>& outputs);
// FNV-1a 64 of a string as 16 hex digits (the stage keys).
std::string digest(const std::string& s);

}  // namespace m2c::pipeline
