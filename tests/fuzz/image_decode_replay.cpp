// Every file of a folder through fima::decodeImage, grey and colour: run under valgrind by the
// normal build's test valgrind.ImageDecodeCorpus over fuzz_image_decode's corpus. OpenCV's
// decoders are not instrumented in the sanitizer build, so ASan does not see a write past an
// image's end inside them; valgrind does (OpenCV 4.6's PAM decoder overflowed the heap that way,
// docs/reliability.md). Exits 1 when the folder holds no file: a test that read nothing fails.
#include <algorithm>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <iterator>
#include <vector>

#include <opencv2/core/utility.hpp>
#include <opencv2/imgcodecs.hpp>

#include "core/common/image_decode.hpp"

int main(int argc, char** argv) {
    if (argc != 2) {
        std::cerr << "usage: image_decode_replay FOLDER\n";
        return 2;
    }
    cv::setNumThreads(0);
    std::vector<std::filesystem::path> files;
    for (const auto& entry : std::filesystem::directory_iterator(argv[1]))
        if (entry.is_regular_file()) files.push_back(entry.path());
    std::sort(files.begin(), files.end());
    int decoded = 0;
    for (const auto& file : files) {
        std::ifstream in(file, std::ios::binary);
        const std::vector<std::uint8_t> bytes((std::istreambuf_iterator<char>(in)), {});
        for (const int flags : {cv::IMREAD_GRAYSCALE, cv::IMREAD_COLOR})
            decoded += fima::decodeImage(bytes, flags) ? 1 : 0;
    }
    std::cout << files.size() << " files, " << decoded << " decodes (grey and colour)\n";
    return files.empty() ? 1 : 0;
}
