// Replays recorded frames as a FrameSource: a video file (anything OpenCV's FFmpeg backend reads)
// or a folder of images with an optional metadata file, paced in real time or as fast as the
// reader asks. docs/camera-and-light.md gives the folder format:
//   frame-000000.png, frame-000001.png, ...   images, in file-name order (zero-padded numbers)
//   frames.jsonl (optional)                   one JSON object a line: {"file": "frame-000000.png",
//                                             "time_ms": 0, ...}; time_ms paces the replay, every
//                                             other field comes out in the frame's metadata
// A file that does not decode is skipped, counted, and named in the next grab result's error
// (GrabResult::skipped, ::error). A replay that yields nothing is a lost camera, not its end: the
// folder gone, an image of it gone (the folder changed: opening again lists it anew), or a whole
// pass without one frame that decodes (every file removed, every one corrupt) make grab() say
// Lost, and open() fails until there is something to replay again. EndOfStream only ends a
// replay (without loop) that delivered frames.
// Thread-safety: thread-bound (FrameSource).
#pragma once

#include <cstdint>
#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "server/camera/frame_source.hpp"
#include "server/camera/pacing.hpp"

namespace cv {
class VideoCapture;
}

namespace fima::server {

struct ReplayOptions {
    std::filesystem::path path; // a video file or a folder of images
    bool real_time = true;      // false: as fast as grab() is called
    double fps = 30;            // pace of frames without a time (images without time_ms); a video's own rate wins
    bool loop = false;          // start again at the end instead of EndOfStream
    // A folder's decoded frames kept, up to this many bytes in all, and given again by each later
    // pass of a loop without reading their files (0: every pass decodes every file). A kept frame
    // whose file is removed is still given (the folder's removal is still a lost camera): for
    // demonstrations and benchmarks, where decoding would cost more than reading the frame.
    std::uint64_t cache_bytes = 0;
};

// The metadata file's name inside a replay folder.
inline constexpr const char* kReplayMetadataFile = "frames.jsonl";

// Errors: an empty path, a rate out of (0, 1000].
[[nodiscard]] Status validate(const ReplayOptions& options);

class ReplaySource final : public FrameSource {
  public:
    struct Counters {
        std::uint64_t frames = 0;
        std::uint64_t skipped = 0; // files that did not decode
        std::uint64_t loops = 0;
    };

    explicit ReplaySource(ReplayOptions options, PacingClock clock = PacingClock::system());
    ~ReplaySource() override;
    ReplaySource(const ReplaySource&) = delete;
    ReplaySource& operator=(const ReplaySource&) = delete;
    ReplaySource(ReplaySource&&) = delete;
    ReplaySource& operator=(ReplaySource&&) = delete;

    [[nodiscard]] std::string id() const override { return options_.path.string(); }
    // Errors: no such path; a folder without images; a metadata line that is not a JSON object,
    // names no image of the folder or one twice, or has a time_ms that is not a number >= the
    // previous one (each error gives the line number); a video OpenCV cannot open.
    [[nodiscard]] Status open() override;
    void close() override;
    [[nodiscard]] bool isOpen() const override { return open_; }
    [[nodiscard]] GrabResult grab(std::chrono::milliseconds timeout) override;
    // Only the pace (fps) can change; a size, exposure or gain is refused: a recording is what it is.
    [[nodiscard]] Status apply(const CameraSettings& settings) override;
    [[nodiscard]] CameraSettings current() const override;

    [[nodiscard]] const Counters& counters() const { return counters_; }
    // Frames of the folder, or of the video where it says (0 when unknown).
    [[nodiscard]] std::size_t frameCount() const;

  private:
    struct Entry {
        std::filesystem::path file;
        std::optional<double> time_ms;
        nlohmann::json metadata; // the line's other fields
        cv::Mat kept;            // its decoded frame, with cache_bytes
    };
    Status openFolder();
    Status readMetadata(const std::filesystem::path& file);
    // The next frame's image, skipping what does not decode; nullopt at the end, or when the
    // next image's file is gone (`vanished` then names it).
    std::optional<cv::Mat> nextImage(SkippedFrames& skipped, nlohmann::json& metadata, std::optional<double>& time_ms,
                                     std::string& vanished);

    ReplayOptions options_;
    PacingClock clock_;
    bool open_ = false;
    std::vector<Entry> entries_;              // folder mode
    std::unique_ptr<cv::VideoCapture> video_; // video mode
    double video_fps_ = 0;
    std::size_t next_ = 0; // next entry (folder) or frame (video) of this pass
    std::uint64_t sequence_ = 0;
    SteadyClock::time_point pass_start_{}; // when this pass's first frame was due
    SteadyClock::time_point last_due_{};   // when the frame before was due
    std::optional<double> first_time_ms_;  // time_ms of this pass's first timed frame
    std::size_t pass_frames_ = 0;          // frames delivered in this pass
    std::optional<GrabResult> pending_;    // read, waiting for its time
    SteadyClock::time_point pending_due_{};
    Counters counters_;
    std::uint64_t kept_bytes_ = 0; // of the entries' kept frames
};

} // namespace fima::server
