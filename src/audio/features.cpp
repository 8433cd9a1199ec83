// The Bailando feature pipeline and its presets (see features.h).
#include "numpy_rounding.h"  // first: no FMA contraction (numpy rounding)

#include "m2c/audio/features.h"

#include <algorithm>
#include <cmath>

#include "m2c/base/error.h"
#include "m2c/base/parallel.h"

namespace m2c::audio {

FeatureConfig feature_preset(const std::string& name) {
  FeatureConfig c;
  c.name = name;
  if (name == "bailando60") {
    c.sr = 30720.0;
    c.cqt.n_octaves = 7;
  } else if (name == "bailando7.5") {
    c.sr = 3840.0;
    c.cqt.n_octaves = 5;
  } else {
    throw Error(str_cat("unknown feature preset '", name, "' (allowed: bailando60, bailando7.5)"));
  }
  c.decode.target_sr = c.sr;
  return c;
}

std::vector<std::string> feature_preset_names() { return {"bailando60", "bailando7.5"}; }

int64_t Features::dims() const {
  return mfcc.cols + mfcc_delta.cols + chroma.cols + 2 + tempogram.cols;
}

std::vector<float> Features::concat() const {
  const int64_t d = dims(), T = n_frames;
  std::vector<float> out(static_cast<size_t>(T * d));
  for (int64_t t = 0; t < T; ++t) {
    float* o = out.data() + t * d;
    for (int64_t j = 0; j < mfcc.cols; ++j) *o++ = mfcc(t, j);
    for (int64_t j = 0; j < mfcc_delta.cols; ++j) *o++ = mfcc_delta(t, j);
    for (int64_t j = 0; j < chroma.cols; ++j) *o++ = chroma(t, j);
    *o++ = onset_env[t];
    *o++ = onset_beat[t];
    for (int64_t j = 0; j < tempogram.cols; ++j) *o++ = static_cast<float>(tempogram(t, j));
  }
  return out;
}

bool streams_stft(int64_t n_samples, const FeatureConfig& c) {
  constexpr int64_t kStreamStftBytes = int64_t{16} << 20;  // D of about 2000 frames at n_fft 2048
  const int64_t frames = stft_frames(n_samples, c.stft), bins = c.stft.n_fft / 2 + 1;
  return frames * bins * static_cast<int64_t>(sizeof(ComplexF)) > kStreamStftBytes;
}

Features extract_features(std::span<const float> y, const FeatureConfig& c) {
  const int64_t n = static_cast<int64_t>(y.size());
  if (n < c.stft.n_fft)
    throw Error(str_cat("audio of ", n, " samples is shorter than one frame (n_fft ", c.stft.n_fft, " samples at ",
                        c.sr, " Hz)"));
  {  // fixed chunks checked in parallel; the first bad chunk is then scanned for the first index
    constexpr int64_t kChunk = 65536;
    const int64_t n_chunks = (n + kChunk - 1) / kChunk;
    std::vector<char> bad(static_cast<size_t>(n_chunks), 0);
    M2C_PARALLEL_FOR
    for (int64_t ci = 0; ci < n_chunks; ++ci) {
      bool ok = true;
      for (int64_t i = ci * kChunk; i < std::min(n, (ci + 1) * kChunk); ++i) ok = ok & std::isfinite(y[i]);
      bad[ci] = !ok;
    }
    for (int64_t ci = 0; ci < n_chunks; ++ci)
      if (bad[ci])
        for (int64_t i = ci * kChunk; i < std::min(n, (ci + 1) * kChunk); ++i)
          if (!std::isfinite(y[i])) throw Error(str_cat("audio has a non-finite sample at index ", i));
  }
  Features f;
  f.sr = c.sr;
  // The mel power spectrogram of y and HPSS of y share one STFT. For long inputs it is never stored
  // (hpss_with_melspec computes it tile by tile); short ones keep D (fewer transforms). Both
  // routes give the same bits, so the threshold is only a speed choice.
  const std::shared_ptr<const Filterbank> fb = cached_mel_filterbank(c.sr, c.stft.n_fft, c.mel);
  HpssSignals hp;
  if (streams_stft(n, c)) {
    HpssMel hm = hpss_with_melspec(y, c.stft, c.hpss, *fb);
    f.melspec = std::move(hm.melspec);
    hp = std::move(hm.signals);
  } else {
    const MatCF d = stft(y, c.stft);
    f.melspec = apply_filterbank_power(*fb, d);
    hp = hpss(y, c.stft, c.hpss, &d);
  }
  f.n_frames = f.melspec.rows;
  // MFCC branch: dB (ref = max), DCT, delta.
  f.melspec_db = power_to_db(f.melspec, c.db, &f.melspec_ref_max);
  f.mfcc = mfcc(f.melspec_db, c.mfcc);
  f.mfcc_delta = delta(f.mfcc, c.delta);
  f.y_harmonic = std::move(hp.harmonic);
  f.y_percussive = std::move(hp.percussive);
  // Chroma of y_h: tuning (piptrack on |STFT(y_h)|), CQT, chroma.
  if (c.estimate_tuning) {
    f.tuning = estimate_tuning_stft(f.y_harmonic, c.stft, c.sr, c.tuning_est);
  } else {
    f.tuning = c.tuning;
  }
  f.cqt_mag = cqt_magnitude(f.y_harmonic, c.sr, f.tuning, c.cqt, &f.cqt_info);
  M2C_CHECK(f.cqt_mag.rows == f.n_frames, "features: CQT has ", f.cqt_mag.rows, " frames, STFT ", f.n_frames,
            " (hop_length of stft and cqt must match)");
  f.chroma = chroma_from_cqt(f.cqt_mag, c.cqt.bins_per_octave, c.cqt.fmin, c.chroma);
  // Onset envelope of y_p, tempogram, beats.
  OnsetResult on = onset_strength(f.y_percussive, c.sr, c.onset);
  f.onset_env = std::move(on.env);
  f.onset_melspec_db = std::move(on.mel_db);
  M2C_CHECK(static_cast<int64_t>(f.onset_env.size()) == f.n_frames, "features: onset envelope has ",
            f.onset_env.size(), " frames, STFT ", f.n_frames);
  f.tempogram = tempogram(f.onset_env, c.tempogram);
  BeatResult b = beat_track(f.onset_env, c.sr, c.beat);
  f.tempo = b.tempo;
  f.beat_frames = b.beats;
  f.beat_frames_untrimmed = std::move(b.beats_untrimmed);
  f.beat_localscore = std::move(b.localscore);
  f.beat_cumscore = std::move(b.cumscore);
  f.tempo_tg_mean = std::move(b.tg_mean);
  f.onset_beat.assign(static_cast<size_t>(f.n_frames), 0.0f);
  for (int64_t t : f.beat_frames) f.onset_beat[t] = 1.0f;
  return f;
}

Features extract_features_file(const std::string& path, const FeatureConfig& c) {
  DecodeConfig dc = c.decode;
  dc.target_sr = c.sr;
  const Audio a = load_audio(path, dc);
  try {
    return extract_features(a.samples, c);
  } catch (const Error& e) {
    throw Error(str_cat("audio '", path, "': ", e.what()), e.hint());
  }
}

}  // namespace m2c::audio
