// The seam under the V4L2 camera: the six system calls it makes (open, ioctl, mmap, munmap, poll,
// close), so that tests drive a fake device (formats, controls, timestamps, a device that
// disappears and comes back) and no camera is needed to test the driver.
// Errors are returned as negative errno values, never through the global errno.
// Thread-safety: SystemV4l2Device is reentrant (plain system calls on the caller's descriptors).
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>

namespace fima::server {

class V4l2Device {
  public:
    virtual ~V4l2Device() = default;
    V4l2Device() = default;
    V4l2Device(const V4l2Device&) = delete;
    V4l2Device& operator=(const V4l2Device&) = delete;
    V4l2Device(V4l2Device&&) = delete;
    V4l2Device& operator=(V4l2Device&&) = delete;

    // A descriptor (>= 0) for `path`, opened read-write and non-blocking, or -errno.
    [[nodiscard]] virtual int open(const std::string& path) = 0;
    virtual void close(int fd) = 0;
    // 0 or -errno (EINTR is retried by the implementation).
    [[nodiscard]] virtual int ioctl(int fd, unsigned long request, void* arg) = 0;
    // Maps `length` bytes of the device at `offset` (a buffer's m.offset) shared read-write into
    // `*address`: 0 or -errno.
    [[nodiscard]] virtual int mmap(int fd, std::size_t length, std::int64_t offset, void** address) = 0;
    virtual void munmap(void* address, std::size_t length) = 0;
    // Waits up to `timeout_ms` for `events` on `fd`: the events that occurred (0 on timeout), or -errno.
    [[nodiscard]] virtual int poll(int fd, short events, int timeout_ms) = 0;
};

// The real thing: the kernel's calls.
class SystemV4l2Device final : public V4l2Device {
  public:
    [[nodiscard]] int open(const std::string& path) override;
    void close(int fd) override;
    [[nodiscard]] int ioctl(int fd, unsigned long request, void* arg) override;
    [[nodiscard]] int mmap(int fd, std::size_t length, std::int64_t offset, void** address) override;
    void munmap(void* address, std::size_t length) override;
    [[nodiscard]] int poll(int fd, short events, int timeout_ms) override;
};

} // namespace fima::server
