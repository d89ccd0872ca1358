#include "server/camera/v4l2_device.hpp"

#include <cerrno>

#include <fcntl.h>
#include <poll.h>
#include <sys/ioctl.h>
#include <sys/mman.h>
#include <unistd.h>

namespace fima::server {

int SystemV4l2Device::open(const std::string& path) {
    const int fd = ::open(path.c_str(), O_RDWR | O_NONBLOCK | O_CLOEXEC); // NOLINT(cppcoreguidelines-pro-type-vararg)
    return fd >= 0 ? fd : -errno;
}

void SystemV4l2Device::close(int fd) { ::close(fd); }

int SystemV4l2Device::ioctl(int fd, unsigned long request, void* arg) {
    int r = 0;
    do {
        r = ::ioctl(fd, request, arg); // NOLINT(cppcoreguidelines-pro-type-vararg)
    } while (r < 0 && errno == EINTR);
    return r < 0 ? -errno : 0;
}

int SystemV4l2Device::mmap(int fd, std::size_t length, std::int64_t offset, void** address) {
    void* p = ::mmap(nullptr, length, PROT_READ | PROT_WRITE, MAP_SHARED, fd, static_cast<off_t>(offset));
    if (p == MAP_FAILED) return -errno; // NOLINT(performance-no-int-to-ptr)
    *address = p;
    return 0;
}

void SystemV4l2Device::munmap(void* address, std::size_t length) { ::munmap(address, length); }

int SystemV4l2Device::poll(int fd, short events, int timeout_ms) {
    pollfd p{fd, events, 0};
    int r = 0;
    do {
        r = ::poll(&p, 1, timeout_ms);
    } while (r < 0 && errno == EINTR);
    if (r < 0) return -errno;
    return r == 0 ? 0 : p.revents;
}

} // namespace fima::server
