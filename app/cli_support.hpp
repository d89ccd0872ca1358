// Small helpers shared by the fima subcommands: lengths with units, atomic file output, errors.
#pragma once

#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <opencv2/core.hpp>

#include "core/common/expected.hpp"
#include "core/common/length.hpp"

namespace fima::app {

// Exit codes of every subcommand.
inline constexpr int kExitOk = 0;
inline constexpr int kExitFailure = 1; // the job ran but found problems (e.g. a marker not read)
inline constexpr int kExitUsage = 2;   // bad input: nothing was done

// Lengths with units ("50mm", "5cm", "2in"): core/common/length.hpp.
using fima::parseLengthMm;

// Writes `bytes` to `path` through a temporary file in the same folder and a rename, so that a
// failure leaves no partial file behind and an existing file is replaced whole or not at all.
[[nodiscard]] Status writeFileAtomic(const std::filesystem::path& path, std::string_view bytes);
[[nodiscard]] Status writeFileAtomic(const std::filesystem::path& path, const std::vector<std::uint8_t>& bytes);

// Reads an image file as 8-bit grey, whatever its depth and channels. Errors: "<file>: no such
// file", "<file>: cannot decode image ...".
[[nodiscard]] Expected<cv::Mat> readGrayImage(const std::string& file);

// The whole file as bytes. Errors (Io), each naming the file: "<file>: no such file", "<file>:
// a folder, not a file", "<file>: cannot read: <reason>".
[[nodiscard]] Expected<std::string> readTextFile(const std::string& file);

// Prints "fima: error: <message>" on stderr.
void printError(std::string_view message);
// Prints "fima: warning: <message>" on stderr.
void printWarning(std::string_view message);

} // namespace fima::app
