#include "app/cli_support.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <fstream>
#include <iostream>
#include <iterator>
#include <system_error>

#include <opencv2/imgcodecs.hpp>

#include "core/common/image_decode.hpp"

namespace fima::app {

Status writeFileAtomic(const std::filesystem::path& path, std::string_view bytes) {
    const std::filesystem::path dir = path.has_parent_path() ? path.parent_path() : std::filesystem::path(".");
    std::string tmpl = (dir / ("." + path.filename().string() + ".tmp-XXXXXX")).string();
    const int fd = mkstemp(tmpl.data());
    if (fd < 0) return ioError("cannot write " + path.string() + ": " + std::generic_category().message(errno));
    const char* p = bytes.data();
    std::size_t left = bytes.size();
    while (left > 0) {
        const ssize_t n = ::write(fd, p, left);
        if (n < 0 && errno == EINTR) continue;
        if (n <= 0) {
            const std::string why = std::generic_category().message(errno);
            ::close(fd);
            ::unlink(tmpl.c_str());
            return ioError("cannot write " + path.string() + ": " + why);
        }
        p += n;
        left -= static_cast<std::size_t>(n);
    }
    // Files are world-readable like any document the user writes (mkstemp makes them 0600).
    const mode_t mask = ::umask(0);
    ::umask(mask);
    ::fchmod(fd, 0666 & ~mask);
    if (::fsync(fd) != 0 || ::close(fd) != 0) {
        const std::string why = std::generic_category().message(errno);
        ::unlink(tmpl.c_str());
        return ioError("cannot write " + path.string() + ": " + why);
    }
    if (std::rename(tmpl.c_str(), path.c_str()) != 0) {
        const std::string why = std::generic_category().message(errno);
        ::unlink(tmpl.c_str());
        return ioError("cannot write " + path.string() + ": " + why);
    }
    return Done{};
}

Status writeFileAtomic(const std::filesystem::path& path, const std::vector<std::uint8_t>& bytes) {
    return writeFileAtomic(path, std::string_view(reinterpret_cast<const char*>(bytes.data()), bytes.size()));
}

Expected<cv::Mat> readGrayImage(const std::string& file) {
    std::error_code ec;
    if (!std::filesystem::is_regular_file(file, ec)) return ioError(file + ": no such file");
    // The header's size checked before OpenCV allocates (core/common/image_decode.hpp).
    auto img = readImageFile(file, cv::IMREAD_GRAYSCALE);
    if (!img) return ioError("cannot decode image: " + img.error().message);
    return img;
}

Expected<std::string> readTextFile(const std::string& file) {
    std::error_code ec;
    if (!std::filesystem::exists(file, ec)) return ioError(file + ": no such file");
    if (std::filesystem::is_directory(file, ec)) return ioError(file + ": a folder, not a file");
    std::ifstream in(file, std::ios::binary);
    if (!in) return ioError(file + ": cannot read: " + std::generic_category().message(errno));
    std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    if (in.bad()) return ioError(file + ": cannot read: " + std::generic_category().message(errno));
    return text;
}

void printError(std::string_view message) { std::cerr << "fima: error: " << message << '\n'; }

void printWarning(std::string_view message) { std::cerr << "fima: warning: " << message << '\n'; }

} // namespace fima::app
