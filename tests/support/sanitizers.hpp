#pragma once
// Which sanitizer a test program is built with, for GCC (__SANITIZE_ADDRESS__, __SANITIZE_THREAD__)
// and clang (__has_feature): FIMA_TEST_ASAN and FIMA_TEST_TSAN are 1 or 0.

#if defined(__SANITIZE_ADDRESS__)
#define FIMA_TEST_ASAN 1
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
#define FIMA_TEST_ASAN 1
#endif
#endif
#ifndef FIMA_TEST_ASAN
#define FIMA_TEST_ASAN 0
#endif

#if defined(__SANITIZE_THREAD__)
#define FIMA_TEST_TSAN 1
#elif defined(__has_feature)
#if __has_feature(thread_sanitizer)
#define FIMA_TEST_TSAN 1
#endif
#endif
#ifndef FIMA_TEST_TSAN
#define FIMA_TEST_TSAN 0
#endif
