// A main for a libFuzzer target in the normal build: every file of a folder through the target's
// LLVMFuzzerTestOneInput (after its LLVMFuzzerInitialize, where it has one), once, in name order.
// The normal build runs the targets that call into libraries the sanitizer build does not
// instrument (OpenCV's decoders, ZXing, libmodbus, protobuf) this way under valgrind over their
// checked-in corpus (tests/fuzz/CMakeLists.txt): ASan does not see a write past a buffer inside
// those libraries, valgrind does (OpenCV 4.6's PAM decoder overflowed the heap that way, and the
// fuzzer passed it; docs/reliability.md). A target's own checks abort as under libFuzzer. Exits 1
// when the folder holds no file: a run that replayed nothing fails.
#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <iterator>
#include <vector>

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size);
extern "C" int LLVMFuzzerInitialize(int* argc, char*** argv) __attribute__((weak));

int main(int argc, char** argv) {
    if (argc != 2) {
        std::cerr << "usage: " << argv[0] << " CORPUS_FOLDER\n";
        return 2;
    }
    if (LLVMFuzzerInitialize != nullptr) LLVMFuzzerInitialize(&argc, &argv);
    std::vector<std::filesystem::path> files;
    for (const auto& entry : std::filesystem::directory_iterator(argv[1]))
        if (entry.is_regular_file()) files.push_back(entry.path());
    std::sort(files.begin(), files.end());
    for (const auto& file : files) {
        std::ifstream in(file, std::ios::binary);
        const std::vector<std::uint8_t> bytes((std::istreambuf_iterator<char>(in)), {});
        LLVMFuzzerTestOneInput(bytes.data(), bytes.size());
    }
    std::cout << argv[0] << ": " << files.size() << " inputs replayed\n";
    return files.empty() ? 1 : 0;
}
