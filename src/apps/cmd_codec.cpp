// `m2c encode --run POSE_RUN --joints X.npy --codes OUT.npy` and `m2c decode --run POSE_RUN
// --codes C.npy --out J.npy`: a dance <-> its up/down pose codes with a pose VQ-VAE run, the same
// encoding and decoding generation uses (generate::PoseCoder). Codes: int64 (2, L), row 0 up,
// row 1 down, L = floor(T / hop) + 1 (hop 8 at Bailando's sizes: the dance is padded with 1..8
// copies of its last frame, as Bailando's test loading does). Joints: (T, 24, 3) or (T, 72) in,
// (hop L, 24, 3) float32 out, 60 fps.
#include <cstdio>

#include "m2c/apps/args.h"
#include "m2c/generate/generate.h"
#include "m2c/io/npy.h"

namespace m2c::apps {

int cmd_encode(const std::vector<std::string>& argv) {
  Args args("encode", "Encode a dance into up/down pose codes with a pose VQ-VAE run.");
  args.option("run", "POSE_RUN", "pose_vqvae run directory", true)
      .option("joints", "X.npy", "(T, 24, 3) or (T, 72) joints at 60 fps, metres, y-up", true)
      .option("codes", "OUT.npy", "output codes, int64 (2, L): row 0 up, row 1 down", true);
  if (!args.parse(argv)) {
    std::fputs(args.usage().c_str(), stdout);
    return 0;
  }
  const std::string in = args.get("joints");
  const io::NdArray a = io::read_npy(in);
  M2C_CHECK((a.ndim() == 3 && a.shape[1] == 24 && a.shape[2] == 3) || (a.ndim() == 2 && a.shape[1] == 72),
            "'", in, "': expected (T, 24, 3) or (T, 72) joints, got ", a.shape_str());
  const generate::PoseCoder coder(args.get("run"));
  const models::PoseCodes pc = coder.encode(a.to_f32(), a.shape[0]);
  const int64_t L = pc.up.numel();
  generate::write_codes(args.get("codes"), pc.up.values(), pc.down.values());
  std::printf("%s: 2 x %lld codes (hop %lld) of %lld frames\n", args.get("codes").c_str(),
              static_cast<long long>(L), static_cast<long long>(coder.hop()),
              static_cast<long long>(a.shape[0]));
  return 0;
}

int cmd_decode(const std::vector<std::string>& argv) {
  Args args("decode", "Decode up/down pose codes into a dance with a pose VQ-VAE run.");
  args.option("run", "POSE_RUN", "pose_vqvae run directory", true)
      .option("codes", "C.npy", "codes, integer (2, L): row 0 up, row 1 down", true)
      .option("out", "J.npy", "output joints (hop L, 24, 3) float32 at 60 fps", true);
  if (!args.parse(argv)) {
    std::fputs(args.usage().c_str(), stdout);
    return 0;
  }
  const std::string in = args.get("codes");
  auto [up, down] = generate::read_codes(in);
  const auto L = static_cast<int64_t>(up.size());
  const generate::PoseCoder coder(args.get("run"));
  const models::PoseCodes pc{tensor::IndexTensor({1, L}, std::move(up)), tensor::IndexTensor({1, L}, std::move(down))};
  int64_t T = 0;
  const std::vector<float> j = coder.decode(pc, &T);
  io::write_npy_f32(args.get("out"), {T, 24, 3}, j.data());
  std::printf("%s: %lld frames (%.2f s at 60 fps) from 2 x %lld codes\n", args.get("out").c_str(),
              static_cast<long long>(T), T / 60.0, static_cast<long long>(L));
  return 0;
}

}  // namespace m2c::apps
