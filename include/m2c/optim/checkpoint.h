// Checkpoints (DESIGN §3): one safetensors file holding
//   <param name>                 every parameter/buffer, PyTorch state-dict names (no "module.")
//   state.<param>.exp_avg|exp_avg_sq|step   the optimizer's moments and per-parameter steps
//   state.step, state.epoch      I64 scalars (TrainState)
//   state.rng.<name>             U64 (6): the 4 xoshiro words, the cached normal's bits, its flag
//   state.<key>                  any extra training state (TrainState::extra, e.g. EMA statistics)
// and, in the header metadata, "config" = the resolved config JSON, "m2c.format" = "checkpoint".
// Written to a temp file and renamed (io::write_safetensors), with a CRC-32 of the payload.
//
// Loading is strict by default: a missing, unexpected or mis-shaped name is one error listing
// all of them (io::check_tensor_names). State entries in the file that no one claimed are
// returned in TrainState::extra (so loaders of extra state can check them); unexpected
// non-"state." names are errors. Values are copied into the existing parameter storage: the
// Var handles held by models and optimizers stay valid.
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <utility>
#include <vector>

#include "m2c/io/config.h"
#include "m2c/io/ndarray.h"
#include "m2c/io/safetensors.h"
#include "m2c/nn/state_dict.h"
#include "m2c/optim/optim.h"

namespace m2c::optim {

struct TrainState {
  int64_t step = 0;
  int64_t epoch = 0;
  // RNG streams to save/restore by name (e.g. {"dropout", &rng}); pointers owned by the caller.
  std::vector<std::pair<std::string, Rng*>> rngs;
  // Extra state, saved as "state.<key>". On load: filled with every unclaimed "state." entry.
  std::map<std::string, io::NdArray> extra;
};

// Writes path atomically. opt may be null (weights + state only).
void save_checkpoint(const std::string& path, const ParamList& params, Adam* opt,
                     const TrainState& ts, const io::Json& config);
// The bytes save_checkpoint writes (to write the same checkpoint to several files).
std::vector<uint8_t> checkpoint_bytes(const ParamList& params, Adam* opt, const TrainState& ts,
                                      const io::Json& config);

struct CheckpointLoadOptions {
  bool strict = true;  // false: missing/unexpected parameter names are allowed (shapes still checked)
};
// Restores params, optimizer state (if opt), ts.step / ts.epoch and every rng listed in ts.rngs.
// Returns the config stored in the metadata (null JSON when there is none).
io::Json load_checkpoint(const std::string& path, const ParamList& params, Adam* opt,
                         TrainState* ts, const CheckpointLoadOptions& opt_load = {});

// Weights only: nn::load_weights / nn::load_state_dict / nn::save_weights (m2c/nn/state_dict.h).

// Rng state <-> the 6-word U64 encoding used under state.rng.<name>.
io::NdArray rng_to_ndarray(const Rng& rng);
void rng_from_ndarray(Rng& rng, const io::NdArray& a, const std::string& what);

}  // namespace m2c::optim
