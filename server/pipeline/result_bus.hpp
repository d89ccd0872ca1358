// The result bus: where the pipeline's results meet their consumers (Modbus, the binary stream,
// the web UI's live view, the recorder). It keeps the latest result of each stream, and gives
// each consumer its own bounded queue: a slow consumer loses its own oldest results (counted),
// never anyone else's, and never slows the pipeline. Consumers that never look at the pixels
// (Modbus, the binary stream) get the results without them, so that a full queue of theirs holds
// no camera images (a 1280x720 frame is 0.9 MB; 64 queued for each of 16 subscribers would be
// about 900 MB).
// Thread-safety: thread-safe (ResultBus and Subscription both).
#pragma once

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "server/pipeline/frame_result.hpp"

namespace fima::server {

using ResultPtr = std::shared_ptr<const FrameResult>;

// Whether a subscriber's results carry the frame's pixels (FrameResult::frame.gray).
enum class Pixels { Keep, Drop };

class Subscription {
  public:
    // Not for direct use: ResultBus::subscribe makes them.
    Subscription(std::size_t capacity, std::function<void()> notify, Pixels pixels = Pixels::Keep,
                 CameraSet cameras = CameraSet::all());

    // The oldest queued result, or null when none.
    [[nodiscard]] ResultPtr tryPop();
    // Waits up to `timeout` for a result; null on timeout or once closed.
    [[nodiscard]] ResultPtr pop(std::chrono::milliseconds timeout);
    [[nodiscard]] std::uint64_t dropped() const;   // results lost because this queue was full
    [[nodiscard]] std::uint64_t delivered() const; // results handed out by tryPop/pop
    [[nodiscard]] std::size_t queued() const;
    // The cameras it gets from the next publish on (results queued before stay).
    void setCameras(CameraSet cameras);
    // Stops delivery; the bus forgets the subscription at its next publish.
    void close();
    [[nodiscard]] bool closed() const;

  private:
    friend class ResultBus;
    void push(const ResultPtr& r); // called by the bus; calls notify_ outside the lock

    mutable std::mutex mutex_;
    std::condition_variable cv_;
    std::deque<ResultPtr> queue_;
    std::size_t capacity_;
    std::function<void()> notify_;
    std::uint64_t dropped_ = 0;
    std::uint64_t delivered_ = 0;
    bool closed_ = false;
    Pixels pixels_;
    std::atomic<std::uint32_t> cameras_; // CameraSet bits
};

class ResultBus final : public ResultSink {
  public:
    void onResult(const ResultPtr& result) override; // publish

    // A new consumer with a queue of `capacity` results. `notify`, if given, is called after each
    // push (from the publishing thread: it must be quick and must not block, e.g. an asio::post).
    // With Pixels::Drop its results are a copy without the frame's pixels (one copy per result,
    // shared by every such subscriber). It gets the results of `cameras` only (FrameResult::camera_number).
    [[nodiscard]] std::shared_ptr<Subscription> subscribe(std::size_t capacity, std::function<void()> notify = {},
                                                          Pixels pixels = Pixels::Keep,
                                                          CameraSet cameras = CameraSet::all());

    // The latest result of `stream` (null before the first).
    [[nodiscard]] ResultPtr latest(const std::string& stream) const;
    [[nodiscard]] std::uint64_t published() const;
    [[nodiscard]] std::size_t subscribers() const;

  private:
    mutable std::mutex mutex_;
    std::map<std::string, ResultPtr, std::less<>> latest_;
    std::vector<std::weak_ptr<Subscription>> subscribers_;
    std::uint64_t published_ = 0;
};

} // namespace fima::server
