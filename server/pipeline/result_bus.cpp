#include "server/pipeline/result_bus.hpp"

#include <algorithm>

namespace fima::server {

Subscription::Subscription(std::size_t capacity, std::function<void()> notify, Pixels pixels, CameraSet cameras)
    : capacity_(std::max<std::size_t>(capacity, 1)), notify_(std::move(notify)), pixels_(pixels),
      cameras_(cameras.bits()) {}

void Subscription::setCameras(CameraSet cameras) { cameras_ = cameras.bits(); }

void Subscription::push(const ResultPtr& r) {
    {
        const std::lock_guard lock(mutex_);
        if (closed_) return;
        queue_.push_back(r);
        if (queue_.size() > capacity_) {
            queue_.pop_front();
            ++dropped_;
        }
    }
    cv_.notify_one();
    if (notify_) notify_();
}

ResultPtr Subscription::tryPop() {
    const std::lock_guard lock(mutex_);
    if (queue_.empty()) return nullptr;
    ResultPtr r = std::move(queue_.front());
    queue_.pop_front();
    ++delivered_;
    return r;
}

ResultPtr Subscription::pop(std::chrono::milliseconds timeout) {
    std::unique_lock lock(mutex_);
    if (!cv_.wait_for(lock, timeout, [&] { return !queue_.empty() || closed_; }) || queue_.empty()) return nullptr;
    ResultPtr r = std::move(queue_.front());
    queue_.pop_front();
    ++delivered_;
    return r;
}

std::uint64_t Subscription::dropped() const {
    const std::lock_guard lock(mutex_);
    return dropped_;
}

std::uint64_t Subscription::delivered() const {
    const std::lock_guard lock(mutex_);
    return delivered_;
}

std::size_t Subscription::queued() const {
    const std::lock_guard lock(mutex_);
    return queue_.size();
}

void Subscription::close() {
    {
        const std::lock_guard lock(mutex_);
        closed_ = true;
        queue_.clear();
    }
    cv_.notify_all();
}

bool Subscription::closed() const {
    const std::lock_guard lock(mutex_);
    return closed_;
}

void ResultBus::onResult(const ResultPtr& result) {
    if (!result) return;
    std::vector<std::shared_ptr<Subscription>> targets;
    {
        const std::lock_guard lock(mutex_);
        latest_[result->stream] = result;
        ++published_;
        std::erase_if(subscribers_, [&](const std::weak_ptr<Subscription>& w) {
            auto s = w.lock();
            if (!s || s->closed()) return true;
            targets.push_back(std::move(s));
            return false;
        });
    }
    // Outside the bus lock: a consumer's notify may call back into the bus.
    ResultPtr without_pixels;
    for (const auto& s : targets) {
        if (!CameraSet::fromBits(s->cameras_.load()).contains(result->camera_number)) continue;
        if (s->pixels_ == Pixels::Keep || result->frame.gray.empty()) {
            s->push(result);
            continue;
        }
        if (!without_pixels) {
            auto copy = std::make_shared<FrameResult>(*result);
            copy->frame.gray.release();
            without_pixels = std::move(copy);
        }
        s->push(without_pixels);
    }
}

std::shared_ptr<Subscription> ResultBus::subscribe(std::size_t capacity, std::function<void()> notify, Pixels pixels,
                                                   CameraSet cameras) {
    auto s = std::make_shared<Subscription>(capacity, std::move(notify), pixels, cameras);
    const std::lock_guard lock(mutex_);
    subscribers_.push_back(s);
    return s;
}

ResultPtr ResultBus::latest(const std::string& stream) const {
    const std::lock_guard lock(mutex_);
    const auto it = latest_.find(stream);
    return it == latest_.end() ? nullptr : it->second;
}

std::uint64_t ResultBus::published() const {
    const std::lock_guard lock(mutex_);
    return published_;
}

std::size_t ResultBus::subscribers() const {
    const std::lock_guard lock(mutex_);
    return static_cast<std::size_t>(std::count_if(subscribers_.begin(), subscribers_.end(), [](const auto& w) {
        const auto s = w.lock();
        return s && !s->closed();
    }));
}

} // namespace fima::server
