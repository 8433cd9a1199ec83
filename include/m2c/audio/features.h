// Bailando's 438-d music feature (REFERENCE.md §1.2, reference/audio/README.md §2): the whole
// extraction as one pure function of the samples and a FeatureConfig whose every knob is explicit.
// Presets "bailando60" (sr 30720, 7 CQT octaves, 60 fps) and "bailando7.5" (sr 3840, 5 octaves,
// 7.5 fps) reproduce librosa 0.8.1 as Bailando calls it; configs/features_bailando.json lists them.
//
// Column order of the (T, 438) array:
//   [mfcc 0:20 | mfcc_delta 20:40 | chroma_cqt 40:52 | onset_env 52 | onset_beat 53 | tempogram 54:438]
#pragma once

#include <span>
#include <string>
#include <vector>

#include "m2c/audio/array.h"
#include "m2c/audio/cqt.h"
#include "m2c/audio/decode.h"
#include "m2c/audio/hpss.h"
#include "m2c/audio/pitch.h"
#include "m2c/audio/rhythm.h"
#include "m2c/audio/spectral.h"

namespace m2c::audio {

struct FeatureConfig {
  std::string name = "bailando60";
  double sr = 30720.0;
  DecodeConfig decode{30720.0, "sinc_medium"};
  StftConfig stft;            // MFCC mel, HPSS and tuning STFTs
  MelConfig mel;              // fmax < 0: sr/2
  PowerToDbConfig db;         // ref = global max
  MfccConfig mfcc;
  DeltaConfig delta;
  HpssConfig hpss;
  bool estimate_tuning = true;
  double tuning = 0.0;        // used when estimate_tuning is false
  TuningConfig tuning_est;
  CqtConfig cqt;
  ChromaConfig chroma;
  OnsetConfig onset;
  TempogramConfig tempogram;
  BeatConfig beat;
  template <class V>
  void fields(V& v) {
    v(name, "name", "", "preset name (recorded in outputs)");
    v(sr, "sr", "(0,inf)", "analysis sample rate in Hz (the audio is resampled to it)");
    v(decode, "decode", "", "decoding and resampling");
    v(stft, "stft", "", "STFT shared by the MFCC mel spectrogram, HPSS and piptrack");
    v(mel, "mel", "", "mel filterbank of the MFCC branch");
    v(db, "db", "", "power_to_db of the MFCC branch");
    v(mfcc, "mfcc", "", "MFCC");
    v(delta, "delta", "", "MFCC delta");
    v(hpss, "hpss", "", "harmonic/percussive separation");
    v(estimate_tuning, "estimate_tuning", "", "estimate the CQT tuning from y_harmonic (librosa tuning=None)");
    v(tuning, "tuning", "[-0.5,0.5]", "fixed tuning (fractions of a CQT bin) when estimate_tuning is false");
    v(tuning_est, "tuning_estimation", "", "estimate_tuning parameters");
    v(cqt, "cqt", "", "constant-Q transform of y_harmonic");
    v(chroma, "chroma", "", "chroma from the CQT");
    v(onset, "onset", "", "onset strength of y_percussive");
    v(tempogram, "tempogram", "", "autocorrelation tempogram of the onset envelope");
    v(beat, "beat", "", "tempo estimation and DP beat tracking");
  }
};

// The named presets ("bailando60", "bailando7.5"); an unknown name is an Error listing them.
FeatureConfig feature_preset(const std::string& name);
std::vector<std::string> feature_preset_names();

struct Features {
  double sr = 0;
  int64_t n_frames = 0;
  // The 438-d pieces.
  MatF mfcc, mfcc_delta, chroma;   // (T,20), (T,20), (T,12)
  std::vector<float> onset_env;    // (T,)
  std::vector<float> onset_beat;   // (T,) 0/1
  MatD tempogram;                  // (T,384)
  double tempo = 0;
  std::vector<int64_t> beat_frames;
  double tuning = 0;
  // Intermediates (reference debug keys).
  MatF melspec, melspec_db;        // (T,128)
  double melspec_ref_max = 0;
  MatF cqt_mag;                    // (T, n_bins)
  CqtInfo cqt_info;
  UninitVector<float> y_harmonic, y_percussive;
  MatF onset_melspec_db;           // (T,128)
  std::vector<double> tempo_tg_mean, beat_localscore, beat_cumscore;
  std::vector<int64_t> beat_frames_untrimmed;

  int64_t dims() const;  // 438 for the presets
  // (T, dims) float32, frames-major, Bailando's column order.
  std::vector<float> concat() const;
};

// Extracts the features of mono float32 samples y at c.sr. Throws m2c::Error for audio shorter
// than one frame (n_fft samples) or with non-finite samples.
Features extract_features(std::span<const float> y, const FeatureConfig& c);
// True when extract_features computes the shared STFT inside HPSS (hpss_with_melspec) instead of
// storing it: inputs whose complex64 STFT would exceed 16 MB. Either route gives the same bits.
bool streams_stft(int64_t n_samples, const FeatureConfig& c);
// load_audio(path, c.decode with target_sr = c.sr) + extract_features; errors name the file.
Features extract_features_file(const std::string& path, const FeatureConfig& c);

}  // namespace m2c::audio
