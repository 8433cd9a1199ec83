// AIST++ motion pickles, split lists and Bailando's JSON files.
#include "m2c/data/aist.h"

#include <algorithm>
#include <cmath>
#include <nlohmann/json.hpp>

#include "m2c/base/error.h"
#include "m2c/base/log.h"
#include "m2c/io/file.h"
#include "m2c/motion/skeleton.h"

namespace m2c::data {

namespace {

const io::NdArray& array_key(const io::PyValue& v, const char* key, const std::string& name) {
  const io::PyValue* p = v.find(key);
  M2C_CHECK(p, "'", name, "': motion has no '", key, "' (keys: ", [&] {
    std::string s;
    for (const auto& k : v.keys()) s += (s.empty() ? "" : ", ") + k;
    return s;
  }(), ")");
  M2C_CHECK(p->is_array(), "'", name, "': ", key, " is a ", p->type_name(), ", expected an ndarray");
  const io::NdArray& a = p->as_array();
  M2C_CHECK(a.dtype == io::DType::kF32 || a.dtype == io::DType::kF64, "'", name, "': ", key,
            " has dtype ", io::dtype_name(a.dtype), ", expected float32 or float64");
  return a;
}

}  // namespace

AistMotion parse_aist_motion(const io::PyValue& v, const std::string& name) {
  M2C_CHECK(v.is_dict(), "'", name, "': not an AIST++ motion (a pickled ", v.type_name(),
            ", expected a dict with smpl_poses, smpl_trans, smpl_scaling)");
  const io::NdArray& poses = array_key(v, "smpl_poses", name);
  const io::NdArray& trans = array_key(v, "smpl_trans", name);
  const io::NdArray& scaling = array_key(v, "smpl_scaling", name);
  const bool p72 = poses.ndim() == 2 && poses.shape[1] == 72;
  const bool p243 = poses.ndim() == 3 && poses.shape[1] == 24 && poses.shape[2] == 3;
  M2C_CHECK(p72 || p243, "'", name, "': smpl_poses has shape ", poses.shape_str(),
            ", expected (N, 72) or (N, 24, 3)");
  const int64_t T = poses.shape[0];
  M2C_CHECK(T >= 1, "'", name, "': smpl_poses has no frames");
  M2C_CHECK(trans.ndim() == 2 && trans.shape[0] == T && trans.shape[1] == 3, "'", name,
            "': smpl_trans has shape ", trans.shape_str(), ", expected (", T, ", 3) to match smpl_poses ",
            poses.shape_str());
  M2C_CHECK(scaling.numel() == 1, "'", name, "': smpl_scaling has shape ", scaling.shape_str(),
            ", expected (1,) or ()");
  AistMotion m;
  m.frames = T;
  m.poses = poses.to_f64();
  m.trans = trans.to_f64();
  m.scaling = scaling.to_f64()[0];
  M2C_CHECK(std::isfinite(m.scaling) && m.scaling > 0, "'", name, "': smpl_scaling ", m.scaling,
            " must be finite and > 0");
  for (int64_t t = 0; t < T; ++t) {
    for (int k = 0; k < 72; ++k)
      M2C_CHECK(std::isfinite(m.poses[t * 72 + k]), "'", name, "': non-finite smpl_poses value ",
                m.poses[t * 72 + k], " at frame ", t, ", joint ", k / 3);
    for (int k = 0; k < 3; ++k)
      M2C_CHECK(std::isfinite(m.trans[t * 3 + k]), "'", name, "': non-finite smpl_trans at frame ", t);
  }
  if (const io::PyValue* l = v.find("smpl_loss")) {
    try {
      m.loss = l->as_double();
    } catch (const Error&) {
      M2C_FAIL("'", name, "': smpl_loss is a ", l->type_name(), ", expected a number");
    }
  }
  return m;
}

AistMotion read_aist_motion(const std::string& path) {
  return parse_aist_motion(io::read_pickle(path), path);
}

std::vector<double> aist_motion_joints(const AistMotion& m) {
  return motion::forward_kinematics(m.poses, m.trans, m.frames, m.scaling);
}

static std::vector<std::string> split_fields(const std::string& seq) {
  std::vector<std::string> f;
  size_t s = 0;
  while (true) {
    const size_t e = seq.find('_', s);
    f.push_back(seq.substr(s, e == std::string::npos ? std::string::npos : e - s));
    if (e == std::string::npos) break;
    s = e + 1;
  }
  return f;
}

std::string music_id_of(const std::string& seq) {
  const auto f = split_fields(seq);
  M2C_CHECK(f.size() == 6 && f[4].size() >= 2 && f[4][0] == 'm', "sequence name '", seq,
            "' is not AIST++-style g<G>_s<S>_c<C>_d<D>_m<G><k>_ch<N>");
  return f[4];
}

std::string genre_of(const std::string& seq) {
  const auto f = split_fields(seq);
  M2C_CHECK(f.size() == 6 && f[0].size() >= 2 && f[0][0] == 'g', "sequence name '", seq,
            "' is not AIST++-style g<G>_s<S>_c<C>_d<D>_m<G><k>_ch<N>");
  return f[0].substr(1);
}

std::vector<std::string> read_name_list(const std::string& path) {
  const std::string text = io::read_text_file(path);
  std::vector<std::string> out;
  size_t s = 0;
  while (s <= text.size()) {
    size_t e = text.find('\n', s);
    if (e == std::string::npos) e = text.size();
    std::string line = text.substr(s, e - s);
    const auto a = line.find_first_not_of(" \t\r\v\f");
    const auto b = line.find_last_not_of(" \t\r\v\f");
    line = a == std::string::npos ? "" : line.substr(a, b - a + 1);
    for (const char* suf : {".json", ".pkl"}) {
      const size_t n = std::char_traits<char>::length(suf);
      if (line.size() > n && line.compare(line.size() - n, n, suf) == 0) line.resize(line.size() - n);
    }
    if (!line.empty()) out.push_back(line);
    s = e + 1;
  }
  return out;
}

std::vector<std::string> AistSplits::train() const {
  std::vector<std::string> out;
  for (const auto& n : train_all)
    if (std::find(ignore.begin(), ignore.end(), n) == ignore.end()) out.push_back(n);
  return out;
}

std::vector<std::string> AistSplits::test_set() const {
  std::vector<std::string> out = test;
  out.insert(out.end(), val.begin(), val.end());
  return out;
}

AistSplits read_aist_splits(const std::string& root) {
  AistSplits s;
  auto need = [&](const char* which) {
    const std::string p = root + "/splits/crossmodal_" + which + ".txt";
    M2C_CHECK(io::file_exists(p), "missing split file '", p, "'");
    return read_name_list(p);
  };
  s.train_all = need("train");
  s.val = need("val");
  s.test = need("test");
  if (io::file_exists(root + "/ignore_list.txt")) {
    s.ignore = read_name_list(root + "/ignore_list.txt");
  } else if (io::file_exists(root + "/splits/ignore_list.txt")) {
    s.ignore = read_name_list(root + "/splits/ignore_list.txt");
  } else {
    log_warn("no ignore_list.txt in '", root, "': nothing is ignored");
  }
  return s;
}

static io::NdArray json_matrix(const nlohmann::json& j, const char* key, const std::string& path) {
  M2C_CHECK(j.is_array() && !j.empty() && j[0].is_array(), "'", path, "': ", key,
            " is not a non-empty list of lists");
  const int64_t T = static_cast<int64_t>(j.size()), C = static_cast<int64_t>(j[0].size());
  std::vector<float> v(static_cast<size_t>(T * C));
  for (int64_t t = 0; t < T; ++t) {
    const auto& row = j[static_cast<size_t>(t)];
    M2C_CHECK(row.is_array() && static_cast<int64_t>(row.size()) == C, "'", path, "': ", key,
              " row ", t, " has ", row.size(), " values, expected ", C);
    for (int64_t c = 0; c < C; ++c) {
      const auto& x = row[static_cast<size_t>(c)];
      M2C_CHECK(x.is_number(), "'", path, "': ", key, "[", t, "][", c, "] is not a number");
      v[static_cast<size_t>(t * C + c)] = x.get<float>();
    }
  }
  return io::make_f32({T, C}, v.data());
}

BailandoJson read_bailando_json(const std::string& path) {
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(io::read_text_file(path));
  } catch (const nlohmann::json::exception& e) {
    M2C_FAIL("'", path, "': not valid JSON (", e.what(), ")");
  }
  M2C_CHECK(j.is_object(), "'", path, "': expected a JSON object with music_array");
  BailandoJson out;
  if (j.contains("id") && j["id"].is_string()) out.id = j["id"].get<std::string>();
  M2C_CHECK(j.contains("music_array"), "'", path, "': no 'music_array'");
  out.music = json_matrix(j["music_array"], "music_array", path);
  if (j.contains("dance_array")) {
    out.dance = json_matrix(j["dance_array"], "dance_array", path);
    M2C_CHECK(out.dance.shape[1] == 72, "'", path, "': dance_array has ", out.dance.shape[1],
              " columns, expected 72");
  }
  return out;
}

}  // namespace m2c::data
