// The versions of the audio libraries this build links (for `m2c info` and bug reports), as the
// libraries report them at run time.
#pragma once

#include <string>
#include <utility>
#include <vector>

namespace m2c::audio {

// {"libsndfile", sf_version_string()}, {"fftw", fftwf_version}, {"libsamplerate", src_get_version()}.
std::vector<std::pair<std::string, std::string>> library_versions();

}  // namespace m2c::audio
