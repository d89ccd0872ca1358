// dm mode (bare Data Matrix symbols) against stock ZXing 1.4 on the whole image, in the same run:
// the synthetic hard-photo set of tests/support/dm_photos.hpp per hardness, and, where
// ../shared/data is present, zxing-cpp's sample folders and its photos without codes (a check,
// not a tuning target). Prints reads, wrong reads and the median time per image.
//   fima_dm_photos_eval [--no-finder] [PER_KIND=40] [SEED=7] [DUMP_DIR]
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include <opencv2/imgcodecs.hpp>

#include "core/detect/detector.hpp"
#include "tests/support/dm_photos.hpp"

using namespace fima;
namespace fs = std::filesystem;

namespace {

struct Tally {
    int images = 0, ours = 0, ours_wrong = 0, zxing = 0, zxing_wrong = 0, only_zxing = 0;
    std::vector<double> ms;
};

double median(std::vector<double> v) {
    if (v.empty()) return 0;
    std::sort(v.begin(), v.end());
    return v[v.size() / 2];
}

bool g_finder = true; // --no-finder: dm mode as it was before the finder-pattern read

detect::DetectorOptions dmOptions() {
    detect::DetectorOptions o;
    o.read_bare_by_finder = g_finder;
    o.mode = detect::DetectMode::DataMatrix;
    o.min_marker_side_px = 8;
    return o;
}

// One image: ours (any detection equal to `want` reads; any other is wrong) and ZXing's.
void score(const cv::Mat& gray, const std::string& want, bool negative, bool use_bytes, Tally& t,
           std::string* what = nullptr) {
    ++t.images;
    const auto start = std::chrono::steady_clock::now();
    const auto result = detect::detect(gray, dmOptions());
    t.ms.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count());
    bool ok = false;
    for (const auto& d : result.data_matrices) {
        const std::string& got = use_bytes ? d.bytes : d.text;
        if (!negative && got == want) {
            ok = true;
        } else {
            ++t.ours_wrong;
        }
    }
    t.ours += ok ? 1 : 0;
    std::string zbytes;
    const std::string z = testing::zxingStockRead(gray, &zbytes);
    const bool zok = !negative && !z.empty() && (use_bytes ? zbytes : z) == want;
    if (!z.empty() && !zok) ++t.zxing_wrong;
    t.zxing += zok ? 1 : 0;
    t.only_zxing += zok && !ok ? 1 : 0;
    if (what != nullptr) *what = (ok ? "ours " : "") + std::string(zok ? "zxing" : "");
}

void printRow(const std::string& name, const Tally& t) {
    std::printf("| %s | %d | %d | %d | %d | %d | %d | %.1f |\n", name.c_str(), t.images, t.ours, t.zxing, t.only_zxing,
                t.ours_wrong, t.zxing_wrong, median(t.ms));
}

std::string slurp(const fs::path& p) {
    std::ifstream in(p, std::ios::binary);
    std::stringstream s;
    s << in.rdbuf();
    return s.str();
}

} // namespace

int main(int argc, char** argv) {
    if (argc > 1 && std::string(argv[1]) == "--no-finder") {
        g_finder = false;
        --argc;
        ++argv;
    }
    if (argc > 2 && std::string(argv[1]) == "--image") { // one image: what dm mode reads in it
        const cv::Mat gray = cv::imread(argv[2], cv::IMREAD_GRAYSCALE);
        for (const auto& d : detect::detect(gray, dmOptions()).data_matrices)
            std::printf("%s\n", d.text.c_str());
        std::printf("zxing: %s\n", testing::zxingStockRead(gray).c_str());
        return 0;
    }
    const int per_kind = argc > 1 ? static_cast<int>(std::strtol(argv[1], nullptr, 10)) : 40;
    const auto seed = static_cast<std::uint32_t>(argc > 2 ? std::strtol(argv[2], nullptr, 10) : 7);
    const std::string dump = argc > 3 ? argv[3] : "";
    const auto photos = testing::renderDmPhotos(per_kind, seed);
    std::map<std::string, Tally> by_kind;
    Tally all;
    int index = 0;
    for (const auto& p : photos) {
        std::string what;
        score(p.image, p.text, false, false, by_kind[testing::hardnessName(p.kind)], &what);
        score(p.image, p.text, false, false, all);
        if (!dump.empty()) {
            char name[128];
            std::snprintf(name, sizeof name, "%03d-%dx%d-%s.png", index, p.rows, p.cols,
                          what.empty() ? "none" : what.c_str());
            cv::imwrite((fs::path(dump) / name).string(), p.image);
        }
        ++index;
    }
    std::printf("synthetic hard photos, %d per kind, seed %u (640x480):\n\n", per_kind, seed);
    std::printf(
        "| set | images | fima dm | stock ZXing 1.4 | ZXing only | fima wrong | ZXing wrong | fima ms (median) |\n");
    std::printf("| --- | --- | --- | --- | --- | --- | --- | --- |\n");
    for (const auto& [name, t] : by_kind)
        printRow(name, t);
    printRow("all", all);

    const fs::path data = fs::path(FIMA_SOURCE_DIR) / ".." / "shared" / "data" / "realworld";
    if (!fs::exists(data)) return 0;
    std::printf("\nshared folders (a check, not a tuning target):\n\n");
    std::printf(
        "| folder | images | fima dm | stock ZXing 1.4 | ZXing only | fima wrong | ZXing wrong | fima ms (median) |\n");
    std::printf("| --- | --- | --- | --- | --- | --- | --- | --- |\n");
    for (const std::string folder : {"datamatrix/datamatrix-1", "datamatrix/datamatrix-2", "datamatrix/datamatrix-4",
                                     "negatives/falsepositives-1"}) {
        const bool negative = folder.rfind("negatives", 0) == 0;
        std::vector<fs::path> files;
        for (const auto& e : fs::directory_iterator(data / folder)) {
            const auto ext = e.path().extension().string();
            if (ext == ".png" || ext == ".jpg") files.push_back(e.path());
        }
        std::sort(files.begin(), files.end());
        Tally t;
        for (const auto& f : files) {
            const cv::Mat gray = cv::imread(f.string(), cv::IMREAD_GRAYSCALE);
            if (gray.empty()) continue;
            fs::path txt = f, bin = f;
            txt.replace_extension(".txt");
            bin.replace_extension(".bin");
            const bool use_bytes = !negative && !fs::exists(txt) && fs::exists(bin);
            const std::string want = negative ? "" : slurp(use_bytes ? bin : txt);
            score(gray, want, negative, use_bytes, t);
        }
        printRow(folder, t);
    }
    return 0;
}
