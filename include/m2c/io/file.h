// Whole-file reads and crash-safe writes. atomic_write() writes to "<path>.tmp.<pid>", fsyncs and
// renames over <path>, so a killed process never leaves a torn file at <path>.
#pragma once

#include <cstdint>
#include <span>
#include <string>
#include <vector>

namespace m2c::io {

// Throws m2c::Error("cannot open '<path>': <strerror>") with a HINT.
std::vector<uint8_t> read_file(const std::string& path);
std::string read_text_file(const std::string& path);
void atomic_write(const std::string& path, std::span<const uint8_t> bytes);
void atomic_write_text(const std::string& path, const std::string& text);
bool file_exists(const std::string& path);
// Creates the directory and its parents; a no-op when it exists.
void make_dirs(const std::string& path);

}  // namespace m2c::io
