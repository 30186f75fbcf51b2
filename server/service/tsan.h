// SHIPCTL_TSAN is 1 in a ThreadSanitizer build (gcc or clang), else 0; with
// it, TSan's annotation interface (__tsan_acquire / __tsan_release), by which
// our code tells TSan about orderings that gRPC enforces inside its
// uninstrumented libraries (docs/tsan-canary.md).
#ifndef SHIPCTL_SERVER_SERVICE_TSAN_H_
#define SHIPCTL_SERVER_SERVICE_TSAN_H_

#if defined(__SANITIZE_THREAD__)
#define SHIPCTL_TSAN 1
#elif defined(__has_feature)
#if __has_feature(thread_sanitizer)
#define SHIPCTL_TSAN 1
#endif
#endif
#ifndef SHIPCTL_TSAN
#define SHIPCTL_TSAN 0
#endif
#if SHIPCTL_TSAN
#include <sanitizer/tsan_interface.h>
#endif

#endif  // SHIPCTL_SERVER_SERVICE_TSAN_H_
