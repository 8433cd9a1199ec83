// The one list of m2c subcommands, and the dispatcher that main() calls.
#include "m2c/apps/commands.h"

#include <cstdio>
#include <exception>
#include <sstream>

#include "m2c/base/error.h"
#include "m2c/base/parallel.h"

namespace m2c::apps {

// Each subcommand's entry point, defined in its cmd_<name>.cpp.
int cmd_info(const std::vector<std::string>& args);
int cmd_features(const std::vector<std::string>& args);
int cmd_evaluate(const std::vector<std::string>& args);
int cmd_synth(const std::vector<std::string>& args);
int cmd_prepare(const std::vector<std::string>& args);
int cmd_train(const std::vector<std::string>& args);
int cmd_generate(const std::vector<std::string>& args);
int cmd_ablate(const std::vector<std::string>& args);
int cmd_demo(const std::vector<std::string>& args);
int cmd_export(const std::vector<std::string>& args);
int cmd_import(const std::vector<std::string>& args);
int cmd_encode(const std::vector<std::string>& args);
int cmd_decode(const std::vector<std::string>& args);

const std::vector<Command>& commands() {
  static const std::vector<Command> kCommands = {
      {"info", "print the build configuration (threads, SIMD, library versions)", cmd_info},
      {"features", "Bailando 438-d music feature (.npy) of an audio file, librosa 0.8.1 parity", cmd_features},
      {"evaluate", "Bailando metrics (FID_k/g, Div_k/g, BAS) of pred vs GT", cmd_evaluate},
      {"synth", "write the synthetic demo corpus in AIST++ layout", cmd_synth},
      {"prepare", "AIST++ or Bailando JSON to the cache (joints + music features)", cmd_prepare},
      {"train", "train a pose_vqvae, m2c or smgpt model from a run config", cmd_train},
      {"generate", "a dance (T, 24, 3) for a song from a trained smgpt run", cmd_generate},
      {"export", "a dance (joints) as BVH or AIST++ SMPL parameters (.pkl/.npz) via inverse kinematics", cmd_export},
      {"import", "a PyTorch (torch.save) or safetensors checkpoint to a run folder", cmd_import},
      {"encode", "a dance (T, 24, 3) to up/down pose codes with a pose VQ-VAE run", cmd_encode},
      {"decode", "up/down pose codes to a dance with a pose VQ-VAE run", cmd_decode},
      {"ablate", "train, generate and evaluate every variant of an ablation table", cmd_ablate},
      {"demo", "the whole pipeline on the SYNTHETIC corpus with tiny configs, with a report", cmd_demo},
  };
  return kCommands;
}

std::string main_usage() {
  std::ostringstream os;
  os << "m2c: M2C + SM-GPT music-to-dance generation on CPU\n\n"
     << "usage: m2c <command> [options]   (m2c <command> --help for its options)\n\ncommands:\n";
  for (const auto& c : commands()) {
    os << "  " << c.name << std::string(c.name ? 12 - std::min<size_t>(12, std::string(c.name).size()) : 0, ' ')
       << c.summary << "\n";
  }
  return os.str();
}

int run_cli(int argc, char** argv) {
  use_cpu_budget();  // threads: the CPUs this process may use, unless OMP_NUM_THREADS says
  std::vector<std::string> args(argv + 1, argv + argc);
  if (args.empty() || args[0] == "--help" || args[0] == "-h" || args[0] == "help") {
    std::fputs(main_usage().c_str(), stdout);
    return args.empty() ? 1 : 0;
  }
  if (args[0] == "--version") {
    std::printf("m2c %s\n", M2C_VERSION);
    return 0;
  }
  for (const auto& c : commands()) {
    if (args[0] != c.name) continue;
    try {
      return c.run(std::vector<std::string>(args.begin() + 1, args.end()));
    } catch (const Error& e) {
      std::fprintf(stderr, "error: %s\n", e.what());
      if (!e.hint().empty()) std::fprintf(stderr, "HINT: %s\n", e.hint().c_str());
      return 1;
    } catch (const std::bad_alloc&) {
      std::fprintf(stderr, "error: out of memory\n");
      return 1;
    } catch (const std::exception& e) {
      std::fprintf(stderr, "error: %s\n", e.what());
      return 1;
    }
  }
  std::fprintf(stderr, "error: unknown command '%s'\n\n%s", args[0].c_str(), main_usage().c_str());
  return 1;
}

}  // namespace m2c::apps
