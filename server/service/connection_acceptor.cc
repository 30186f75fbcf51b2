#include "server/service/connection_acceptor.h"

#include <fcntl.h>
#include <netdb.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <sys/eventfd.h>
#include <sys/resource.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "common/log.h"

namespace shipctl {
namespace {

int64_t NowNs() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(
             std::chrono::steady_clock::now().time_since_epoch())
      .count();
}

constexpr int64_t kMs = 1000 * 1000;
// How often the open-connection count is refreshed when nothing forces it
// (a sweep is one fstat per open connection).
constexpr int64_t kSweepEveryNs = 1000 * kMs;
// At the cap, a refusal first looks again whether gRPC has closed some, but
// not more often than this.
constexpr int64_t kSweepAtCapNs = 20 * kMs;
constexpr int64_t kLogEveryNs = 1000 * kMs;

bool IsSocket(int fd, ino_t* ino) {
  struct stat st;
  if (fstat(fd, &st) != 0 || !S_ISSOCK(st.st_mode)) return false;
  *ino = st.st_ino;
  return true;
}

}  // namespace

uint64_t RaiseOpenFileLimit() {
  rlimit lim{};
  if (getrlimit(RLIMIT_NOFILE, &lim) != 0) return 0;
  if (lim.rlim_cur < lim.rlim_max) {
    rlimit raised = lim;
    raised.rlim_cur = lim.rlim_max;
    if (setrlimit(RLIMIT_NOFILE, &raised) == 0) lim = raised;
  }
  return lim.rlim_cur == RLIM_INFINITY ? UINT64_MAX : static_cast<uint64_t>(lim.rlim_cur);
}

int EffectiveMaxConnections(int requested) {
  rlimit lim{};
  uint64_t nofile = 1 << 20;
  if (getrlimit(RLIMIT_NOFILE, &lim) == 0 && lim.rlim_cur != RLIM_INFINITY) {
    nofile = lim.rlim_cur;
  }
  // gRPC's own descriptors (epoll, wakeups, a thread pool), the metrics
  // endpoint's sockets, snapshot files, stdio: 64, or an eighth of the
  // limit when that is more.
  const uint64_t reserve = std::max<uint64_t>(64, nofile / 8);
  const uint64_t fit = nofile > reserve + 1 ? nofile - reserve : 1;
  const uint64_t want = requested > 0 ? static_cast<uint64_t>(requested) : fit;
  return static_cast<int>(std::max<uint64_t>(1, std::min<uint64_t>({want, fit, 1 << 30})));
}

absl::StatusOr<std::unique_ptr<ConnectionAcceptor>> ConnectionAcceptor::Listen(
    const std::string& host, int port, ConnectionAcceptorOptions options) {
  if (options.max_connections < 1) {
    return absl::InvalidArgumentError("max_connections must be >= 1");
  }
  addrinfo hints{};
  hints.ai_family = AF_UNSPEC;
  hints.ai_socktype = SOCK_STREAM;
  hints.ai_flags = AI_PASSIVE | AI_NUMERICSERV;
  addrinfo* found = nullptr;
  // "localhost" means the IPv4 loopback, as a plain 127.0.0.1 would.
  const std::string name = host == "localhost" ? "127.0.0.1" : host;
  const std::string service = std::to_string(port);
  if (const int rc = getaddrinfo(name.c_str(), service.c_str(), &hints, &found); rc != 0) {
    return absl::UnavailableError(
        absl::StrCat("cannot listen on ", host, ":", port, ": ", gai_strerror(rc)));
  }
  std::unique_ptr<ConnectionAcceptor> acceptor(new ConnectionAcceptor);
  acceptor->options_ = std::move(options);
  std::string error = "no address";
  for (addrinfo* ai = found; ai != nullptr; ai = ai->ai_next) {
    const int fd = socket(ai->ai_family, ai->ai_socktype | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
    if (fd < 0) {
      error = std::strerror(errno);
      continue;
    }
    const int one = 1, zero = 0;
    setsockopt(fd, SOL_SOCKET, SO_REUSEADDR, &one, sizeof(one));
    // "[::]" serves IPv4 too, as gRPC's listener does.
    if (ai->ai_family == AF_INET6) setsockopt(fd, IPPROTO_IPV6, IPV6_V6ONLY, &zero, sizeof(zero));
    if (bind(fd, ai->ai_addr, ai->ai_addrlen) != 0 || listen(fd, acceptor->options_.backlog) != 0) {
      error = std::strerror(errno);
      close(fd);
      continue;
    }
    sockaddr_storage bound{};
    socklen_t len = sizeof(bound);
    getsockname(fd, reinterpret_cast<sockaddr*>(&bound), &len);
    acceptor->port_ = bound.ss_family == AF_INET6
                          ? ntohs(reinterpret_cast<sockaddr_in6*>(&bound)->sin6_port)
                          : ntohs(reinterpret_cast<sockaddr_in*>(&bound)->sin_port);
    acceptor->listen_fd_ = fd;
    break;
  }
  freeaddrinfo(found);
  if (acceptor->listen_fd_ < 0) {
    return absl::UnavailableError(absl::StrCat("cannot listen on ", host, ":", port, ": ", error));
  }
  acceptor->wake_fd_ = eventfd(0, EFD_NONBLOCK | EFD_CLOEXEC);
  acceptor->spare_fd_ = open("/dev/null", O_RDONLY | O_CLOEXEC);
  if (acceptor->wake_fd_ < 0) {
    return absl::UnavailableError(absl::StrCat("eventfd: ", std::strerror(errno)));
  }
  return acceptor;
}

ConnectionAcceptor::~ConnectionAcceptor() {
  Stop();
  if (wake_fd_ >= 0) close(wake_fd_);
  if (spare_fd_ >= 0) close(spare_fd_);
}

void ConnectionAcceptor::Start(
    std::unique_ptr<grpc::experimental::ExternalConnectionAcceptor> sink) {
  sink_ = std::move(sink);
  thread_ = std::thread([this] { Loop(); });
}

void ConnectionAcceptor::Stop() {
  if (stopped_) return;
  stopped_ = true;
  stopping_.store(true, std::memory_order_release);
  if (thread_.joinable()) {
    const uint64_t one = 1;
    [[maybe_unused]] const ssize_t n = write(wake_fd_, &one, sizeof(one));
    thread_.join();
  }
  if (listen_fd_ >= 0) close(listen_fd_);
  listen_fd_ = -1;
}

void ConnectionAcceptor::Log(const std::string& line) {
  if (options_.log) {
    options_.log(line);
  } else {
    LogWarning(line);
  }
}

void ConnectionAcceptor::Sweep() {
  last_sweep_ns_ = NowNs();
  for (auto it = handed_.begin(); it != handed_.end();) {
    ino_t ino = 0;
    if (!IsSocket(it->first, &ino) || ino != it->second) {
      handed_.erase(it++);
    } else {
      ++it;
    }
  }
  open_.store(static_cast<int>(handed_.size()), std::memory_order_relaxed);
}

void ConnectionAcceptor::Loop() {
  bool failed = false;
  std::string failure;
  uint64_t refused_since_log = 0, dropped_since_log = 0;
  while (!stopping_.load(std::memory_order_acquire) && !failed) {
    pollfd fds[2] = {{listen_fd_, POLLIN, 0}, {wake_fd_, POLLIN, 0}};
    const int ready = poll(fds, 2, static_cast<int>(kSweepEveryNs / kMs));
    if (ready < 0 && errno != EINTR) {
      failed = true;
      failure = absl::StrCat("poll on the listening socket: ", std::strerror(errno));
      break;
    }
    if (NowNs() - last_sweep_ns_ >= kSweepEveryNs) Sweep();
    if (ready <= 0 || (fds[0].revents & (POLLIN | POLLERR | POLLHUP | POLLNVAL)) == 0) continue;
    if (fds[0].revents & POLLNVAL) {
      failed = true;
      failure = "the listening socket is gone";
      break;
    }
    // Drain what is pending; the loop comes back to poll between bursts so
    // that Stop() is seen.
    for (int burst = 0; burst < 256 && !stopping_.load(std::memory_order_acquire); ++burst) {
      const int fd = accept4(listen_fd_, nullptr, nullptr, SOCK_NONBLOCK | SOCK_CLOEXEC);
      if (fd < 0) {
        const int err = errno;
        if (err == EAGAIN || err == EWOULDBLOCK) break;
        if (err == EINTR || err == ECONNABORTED || err == EPROTO || err == EPERM ||
            err == ENETDOWN || err == ENOPROTOOPT || err == EHOSTDOWN || err == ENONET ||
            err == EHOSTUNREACH || err == EOPNOTSUPP || err == ENETUNREACH) {
          continue;  // that connection failed, not the listener (accept(2))
        }
        if (err == EMFILE || err == ENFILE || err == ENOBUFS || err == ENOMEM) {
          // Out of descriptors or memory: drop the connection at the head of
          // the queue (else poll reports it forever) and back off, so the
          // connections already served keep the CPU.
          if (spare_fd_ >= 0) {
            close(spare_fd_);
            spare_fd_ = -1;
            const int victim = accept4(listen_fd_, nullptr, nullptr, SOCK_CLOEXEC);
            if (victim >= 0) close(victim);
            spare_fd_ = open("/dev/null", O_RDONLY | O_CLOEXEC);
          }
          dropped_no_fd_.fetch_add(1, std::memory_order_relaxed);
          ++dropped_since_log;
          Sweep();
          std::this_thread::sleep_for(std::chrono::milliseconds(10));
          break;
        }
        failed = true;
        failure = absl::StrCat("accept on the listening socket: ", std::strerror(err));
        break;
      }
      if (static_cast<int>(handed_.size()) >= options_.max_connections &&
          NowNs() - last_sweep_ns_ >= kSweepAtCapNs) {
        Sweep();
      }
      if (static_cast<int>(handed_.size()) >= options_.max_connections) {
        // Reset rather than a polite FIN: the client learns at once.
        const linger reset{1, 0};
        setsockopt(fd, SOL_SOCKET, SO_LINGER, &reset, sizeof(reset));
        close(fd);
        refused_at_cap_.fetch_add(1, std::memory_order_relaxed);
        ++refused_since_log;
        continue;
      }
      ino_t ino = 0;
      if (!IsSocket(fd, &ino)) {
        close(fd);
        continue;
      }
      const int one = 1;
      setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof(one));
      handed_[fd] = ino;  // a reused number: gRPC closed the old one
      open_.store(static_cast<int>(handed_.size()), std::memory_order_relaxed);
      grpc::experimental::ExternalConnectionAcceptor::NewConnectionParameters params;
      params.listener_fd = listen_fd_;
      params.fd = fd;
      sink_->HandleNewConnection(&params);
    }
    if (!failed && (fds[0].revents & (POLLERR | POLLHUP)) != 0) {
      // A listening socket in order never reports these; going on would spin.
      failed = true;
      failure = "accept: the listening socket reports an error or hang-up";
    }
    if ((refused_since_log > 0 || dropped_since_log > 0) && NowNs() - last_log_ns_ >= kLogEveryNs) {
      last_log_ns_ = NowNs();
      Log(absl::StrCat("connections: ", refused_since_log, " refused at --max_connections=",
                       options_.max_connections, ", ", dropped_since_log,
                       " dropped for lack of file descriptors (", handed_.size(), " open)"));
      refused_since_log = dropped_since_log = 0;
    }
  }
  if (failed) {
    Log(absl::StrCat("listener failed: ", failure));
    if (options_.on_failure) options_.on_failure(failure);
  }
}

}  // namespace shipctl
