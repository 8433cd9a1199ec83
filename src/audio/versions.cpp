// Run-time version strings of libsndfile, FFTW (single precision) and libsamplerate.
#include "m2c/audio/versions.h"

#include <fftw3.h>
#include <samplerate.h>
#include <sndfile.h>

namespace m2c::audio {

std::vector<std::pair<std::string, std::string>> library_versions() {
  return {{"libsndfile", sf_version_string()}, {"fftw", fftwf_version}, {"libsamplerate", src_get_version()}};
}

}  // namespace m2c::audio
