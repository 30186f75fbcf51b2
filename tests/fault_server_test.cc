// Faults and overload against an in-process ShipServer on port 0:
//  - a client that vanishes mid-stream without closing its connection (a TCP
//    proxy that stops moving bytes, so no FIN, no RST, no ping ack) has its
//    stream reaped by the server's keepalive, and its session stays usable
//    from a new stream;
//  - a client that stops reading replies blocks no other session;
//  - beyond max_streams / max_inflight_steps a request is refused with
//    RESOURCE_EXHAUSTED at once (not queued), and a request whose deadline
//    has passed is dropped unprocessed (DEADLINE_EXCEEDED); all counted.
#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdlib>
#include <map>
#include <memory>
#include <mutex>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "absl/strings/match.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "absl/time/clock.h"
#include "absl/time/time.h"
#include "gtest/gtest.h"
#include <grpcpp/grpcpp.h>

#include "server/service/ship_server.h"
#include "shipctl/v1/control_service.grpc.pb.h"
#include "tests/testing/requests.h"

namespace shipctl {
namespace {

constexpr double kTa = 0.5;
using Stream = grpc::ClientReaderWriter<v1::StepRequest, v1::StepReply>;

v1::CreateSessionRequest ValidCreate(int horizon = 0) {
  v1::CreateSessionRequest req = test_support::StraightLineCreate("", 100000);
  if (horizon > 0) {
    // A long prediction (big replies) from a cheap QP (Nc = 1).
    req.mutable_config()->mutable_mpc()->set_horizon(horizon);
    req.mutable_config()->mutable_mpc()->set_control_horizon(1);
  }
  return req;
}

v1::StepRequest StepAt(const std::string& id, uint64_t k, bool prediction = false) {
  return test_support::StepOnLine(
      id, k, {.sample_time_s = kTa, .x_offset_m = -0.5, .y_m = 0.3, .want_prediction = prediction});
}

std::unique_ptr<grpc::ClientContext> Ctx(int seconds = 20) {
  auto ctx = std::make_unique<grpc::ClientContext>();
  ctx->set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(seconds));
  return ctx;
}

template <typename Pred>
bool WaitUntil(Pred done, int seconds = 30) {
  const auto end = std::chrono::steady_clock::now() + std::chrono::seconds(seconds);
  while (std::chrono::steady_clock::now() < end) {
    if (done()) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  return done();
}

// The value of the first sample of `name` whose labels contain every one of
// `labels` (e.g. {"method=\"Step\""}), or 0 when there is none.
double MetricValue(const std::string& text, const std::string& name,
                   const std::vector<std::string>& labels = {}) {
  for (absl::string_view line : absl::StrSplit(text, '\n')) {
    if (!absl::StartsWith(line, name)) continue;
    const absl::string_view rest = line.substr(name.size());
    if (rest.empty() || (rest[0] != ' ' && rest[0] != '{')) continue;
    bool match = true;
    for (const std::string& l : labels) match = match && absl::StrContains(rest, l);
    if (!match) continue;
    double v = 0;
    if (absl::SimpleAtod(line.substr(line.rfind(' ') + 1), &v)) return v;
  }
  return 0;
}

// A loopback TCP proxy to `target_port` that can freeze: stop moving bytes
// in both directions while keeping every socket open, like a peer that has
// vanished behind a dead network path.
class FreezableProxy {
 public:
  explicit FreezableProxy(int target_port) : target_port_(target_port) {
    listen_fd_ = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
    sockaddr_in addr{};
    addr.sin_family = AF_INET;
    addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    addr.sin_port = 0;
    ::bind(listen_fd_, reinterpret_cast<sockaddr*>(&addr), sizeof addr);
    ::listen(listen_fd_, 16);
    socklen_t len = sizeof addr;
    ::getsockname(listen_fd_, reinterpret_cast<sockaddr*>(&addr), &len);
    port_ = ntohs(addr.sin_port);
    thread_ = std::thread([this] { Loop(); });
  }
  ~FreezableProxy() {
    stop_ = true;
    thread_.join();
    for (auto& [fd, peer] : peers_) ::close(fd);
    ::close(listen_fd_);
  }
  int port() const { return port_; }
  void Freeze() { frozen_ = true; }
  int connections() const { return connections_; }

 private:
  void Loop() {
    std::vector<char> buf(1 << 16);
    while (!stop_) {
      std::vector<pollfd> fds = {{listen_fd_, POLLIN, 0}};
      if (!frozen_) {
        for (const auto& [fd, peer] : peers_) fds.push_back({fd, POLLIN, 0});
      }
      if (::poll(fds.data(), fds.size(), 20) <= 0) continue;
      if (fds[0].revents & POLLIN) Accept();
      for (size_t i = 1; i < fds.size() && !frozen_; ++i) {
        if (!(fds[i].revents & (POLLIN | POLLHUP | POLLERR))) continue;
        const int fd = fds[i].fd;
        auto it = peers_.find(fd);
        if (it == peers_.end()) continue;
        const ssize_t n = ::read(fd, buf.data(), buf.size());
        if (n <= 0) {
          const int peer = it->second;
          ::close(fd);
          ::close(peer);
          peers_.erase(fd);
          peers_.erase(peer);
          continue;
        }
        for (ssize_t done = 0; done < n;) {
          const ssize_t w = ::write(it->second, buf.data() + done, n - done);
          if (w <= 0) break;
          done += w;
        }
      }
    }
  }
  void Accept() {
    const int client = ::accept4(listen_fd_, nullptr, nullptr, SOCK_CLOEXEC);
    if (client < 0) return;
    const int server = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
    sockaddr_in addr{};
    addr.sin_family = AF_INET;
    addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    addr.sin_port = htons(target_port_);
    if (::connect(server, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0) {
      ::close(client);
      ::close(server);
      return;
    }
    const int one = 1;
    ::setsockopt(client, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
    ::setsockopt(server, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
    peers_[client] = server;
    peers_[server] = client;
    ++connections_;
  }

  const int target_port_;
  int listen_fd_ = -1;
  int port_ = 0;
  std::atomic<bool> stop_{false};
  std::atomic<bool> frozen_{false};
  std::atomic<int> connections_{0};
  std::map<int, int> peers_;  // fd -> the other end; only the proxy thread touches it
  std::thread thread_;
};

class FaultTest : public ::testing::Test {
 protected:
  void Start(ShipServerOptions options) {
    options.listen = "127.0.0.1:0";
    absl::StatusOr<std::unique_ptr<ShipServer>> server = ShipServer::Start(options);
    ASSERT_TRUE(server.ok()) << server.status();
    server_ = *std::move(server);
    channel_ = grpc::CreateChannel(server_->address(), grpc::InsecureChannelCredentials());
    stub_ = v1::ShipControl::NewStub(channel_);
  }
  // A channel of its own (its own TCP connection), so one client's troubles
  // cannot be blamed on another's connection.
  std::unique_ptr<v1::ShipControl::Stub> NewStub(const std::string& target) {
    grpc::ChannelArguments args;
    args.SetInt(GRPC_ARG_USE_LOCAL_SUBCHANNEL_POOL, 1);
    return v1::ShipControl::NewStub(
        grpc::CreateCustomChannel(target, grpc::InsecureChannelCredentials(), args));
  }
  std::string MustCreate(int horizon = 0) {
    v1::CreateSessionResponse resp;
    grpc::Status s = stub_->CreateSession(Ctx().get(), ValidCreate(horizon), &resp);
    EXPECT_TRUE(s.ok()) << s.error_message();
    return resp.session_id();
  }
  grpc::Status Step(const v1::StepRequest& req, v1::StepReply* reply, int seconds = 20) {
    return stub_->Step(Ctx(seconds).get(), req, reply);
  }
  std::string Metrics() const { return server_->metrics().TextFormat(); }

  std::unique_ptr<ShipServer> server_;
  std::shared_ptr<grpc::Channel> channel_;
  std::unique_ptr<v1::ShipControl::Stub> stub_;
};

TEST_F(FaultTest, KeepaliveReapsAStreamWhoseClientVanishedAndTheSessionStaysUsable) {
  ShipServerOptions options;
  options.keepalive_time = absl::Milliseconds(200);
  options.keepalive_timeout = absl::Milliseconds(300);
  Start(options);
  const std::string id = MustCreate();
  FreezableProxy proxy(server_->port());

  // A client behind the proxy opens a stream and steps once.
  auto vanishing = NewStub(absl::StrCat("127.0.0.1:", proxy.port()));
  grpc::ClientContext ctx;  // no deadline: only keepalive can end it
  std::unique_ptr<Stream> stream = vanishing->Control(&ctx);
  v1::StepReply reply;
  ASSERT_TRUE(stream->Write(StepAt(id, 1)));
  ASSERT_TRUE(stream->Read(&reply));
  EXPECT_EQ(reply.seq(), 1u);
  EXPECT_EQ(MetricValue(Metrics(), "shipctl_open_streams"), 1);

  // It vanishes: not a byte more either way, and no FIN or RST.
  proxy.Freeze();
  ASSERT_TRUE(WaitUntil([&] { return MetricValue(Metrics(), "shipctl_open_streams") == 0; }))
      << "the server never reaped the dead client's stream\n"
      << Metrics();
  EXPECT_EQ(MetricValue(Metrics(), "shipctl_rpcs_total", {"method=\"Control\""}), 1) << Metrics();

  // The session is intact and usable from a new stream on a new connection.
  v1::SessionInfo info;
  ASSERT_TRUE(stub_
                  ->GetSession(
                      Ctx().get(),
                      [&] {
                        v1::GetSessionRequest r;
                        r.set_session_id(id);
                        return r;
                      }(),
                      &info)
                  .ok());
  EXPECT_EQ(info.last_seq(), 1u);
  auto fresh = NewStub(server_->address());
  auto fresh_ctx = Ctx();
  std::unique_ptr<Stream> again = fresh->Control(fresh_ctx.get());
  for (uint64_t k = 2; k <= 4; ++k) {
    ASSERT_TRUE(again->Write(StepAt(id, k)));
    ASSERT_TRUE(again->Read(&reply));
    EXPECT_EQ(reply.seq(), k);
  }
  again->WritesDone();
  EXPECT_TRUE(again->Finish().ok());
  ctx.TryCancel();
  stream->Finish();
}

TEST_F(FaultTest, ASlowReaderBlocksNoOtherSession) {
  Start(ShipServerOptions{});
  const std::string slow_id = MustCreate(/*horizon=*/200);  // big replies with predictions
  const std::string other_id = MustCreate();

  // The slow client sends steps as fast as it can and never reads a reply.
  auto slow_stub = NewStub(server_->address());
  grpc::ClientContext slow_ctx;
  std::unique_ptr<Stream> slow = slow_stub->Control(&slow_ctx);
  std::atomic<uint64_t> sent{0};
  std::thread writer([&] {
    for (uint64_t k = 1; k <= 100000; ++k) {
      if (!slow->Write(StepAt(slow_id, k, /*prediction=*/true))) break;
      sent = k;
    }
  });
  // The server answers until the unread replies fill the flow-control
  // windows; then its handler blocks in Write and stops reading requests.
  uint64_t stalled_at = 0;
  // Stalled: no progress over 2 s (four 500 ms looks). A single 500 ms
  // pause is not enough: under ThreadSanitizer on a loaded CI box the server
  // has paused that long mid-way and then carried on.
  ASSERT_TRUE(WaitUntil(
      [&] {
        absl::StatusOr<v1::SessionInfo> a = server_->sessions().Get(slow_id);
        if (!a.ok() || a->last_seq() == 0) return false;
        for (int look = 0; look < 4; ++look) {
          std::this_thread::sleep_for(std::chrono::milliseconds(500));
          absl::StatusOr<v1::SessionInfo> b = server_->sessions().Get(slow_id);
          if (!b.ok() || a->last_seq() != b->last_seq()) return false;
        }
        stalled_at = a->last_seq();
        return true;
      },
      60))
      << "the slow stream never stalled";
  EXPECT_GE(sent.load(), stalled_at);
  RecordProperty("replies_before_stall", static_cast<int>(stalled_at));

  // Everyone else carries on: unary steps, a stream of their own, and calls
  // on the slow client's own session.
  v1::StepReply reply;
  for (uint64_t k = 1; k <= 20; ++k) {
    grpc::Status s = Step(StepAt(other_id, k), &reply);
    ASSERT_TRUE(s.ok()) << s.error_message();
  }
  auto ctx = Ctx();
  std::unique_ptr<Stream> stream = stub_->Control(ctx.get());
  for (uint64_t k = 21; k <= 40; ++k) {
    ASSERT_TRUE(stream->Write(StepAt(other_id, k)));
    ASSERT_TRUE(stream->Read(&reply));
    EXPECT_EQ(reply.seq(), k);
  }
  stream->WritesDone();
  EXPECT_TRUE(stream->Finish().ok());
  absl::StatusOr<v1::SessionInfo> info = server_->sessions().Get(slow_id);
  ASSERT_TRUE(info.ok());
  EXPECT_EQ(info->last_seq(), stalled_at) << "still stalled";
  // Even the slow client's session can be stepped from elsewhere (its lock
  // is not held while the reply waits to be sent).
  ASSERT_TRUE(Step(StepAt(slow_id, stalled_at + 1), &reply).ok());

  slow_ctx.TryCancel();
  writer.join();
  slow->Finish();
  ASSERT_TRUE(WaitUntil([&] { return MetricValue(Metrics(), "shipctl_open_streams") == 0; }));
}

TEST_F(FaultTest, BeyondMaxStreamsTheNextStreamIsRefusedAtOnce) {
  ShipServerOptions options;
  options.max_streams = 2;
  Start(options);
  const std::string id[3] = {MustCreate(), MustCreate(), MustCreate()};
  std::unique_ptr<grpc::ClientContext> ctx[3];
  std::unique_ptr<Stream> stream[3];
  v1::StepReply reply;
  for (int i = 0; i < 2; ++i) {
    ctx[i] = Ctx();
    stream[i] = stub_->Control(ctx[i].get());
    ASSERT_TRUE(stream[i]->Write(StepAt(id[i], 1)));
    ASSERT_TRUE(stream[i]->Read(&reply));
  }
  // The third is refused before it steps anything.
  ctx[2] = Ctx();
  stream[2] = stub_->Control(ctx[2].get());
  stream[2]->Write(StepAt(id[2], 1));
  EXPECT_FALSE(stream[2]->Read(&reply));
  grpc::Status s = stream[2]->Finish();
  EXPECT_EQ(s.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED) << s.error_message();
  EXPECT_TRUE(absl::StrContains(s.error_message(), "2 Control streams")) << s.error_message();
  absl::StatusOr<v1::SessionInfo> info = server_->sessions().Get(id[2]);
  ASSERT_TRUE(info.ok());
  EXPECT_EQ(info->steps(), 0u);
  EXPECT_EQ(MetricValue(Metrics(), "shipctl_requests_shed_total", {"reason=\"max_streams\""}), 1);
  // Unary calls are not streams: they still go through.
  ASSERT_TRUE(Step(StepAt(id[2], 1), &reply).ok());
  // Closing a stream frees its slot.
  stream[0]->WritesDone();
  ASSERT_TRUE(stream[0]->Finish().ok());
  ctx[2] = Ctx();
  stream[2] = stub_->Control(ctx[2].get());
  ASSERT_TRUE(stream[2]->Write(StepAt(id[2], 2)));
  ASSERT_TRUE(stream[2]->Read(&reply));
  EXPECT_EQ(reply.seq(), 2u);
  for (int i = 1; i < 3; ++i) {
    stream[i]->WritesDone();
    EXPECT_TRUE(stream[i]->Finish().ok());
  }
}

TEST_F(FaultTest, BeyondMaxInflightStepsAStepIsRefusedAtOnceNotQueued) {
  // Steps that enter the in-flight region wait here until released. Shared
  // with the hook, so that it outlives the server's handler threads.
  struct Gate {
    std::mutex mu;
    std::condition_variable cv;
    int arrived = 0;
    bool release = false;
  };
  auto gate = std::make_shared<Gate>();
  std::mutex& mu = gate->mu;
  std::condition_variable& cv = gate->cv;
  int& arrived = gate->arrived;
  bool& release = gate->release;
  ShipServerOptions options;
  options.max_inflight_steps = 2;
  options.before_step = [gate] {
    std::unique_lock<std::mutex> lock(gate->mu);
    ++gate->arrived;
    gate->cv.notify_all();
    gate->cv.wait(lock, [&] { return gate->release; });
  };
  Start(options);
  const std::string id[3] = {MustCreate(), MustCreate(), MustCreate()};

  std::vector<std::thread> held;
  std::atomic<int> held_ok{0};
  for (int i = 0; i < 2; ++i) {
    held.emplace_back([&, i] {
      v1::StepReply reply;
      if (Step(StepAt(id[i], 1), &reply, 60).ok()) ++held_ok;
    });
  }
  {
    std::unique_lock<std::mutex> lock(mu);
    ASSERT_TRUE(cv.wait_for(lock, std::chrono::seconds(30), [&] { return arrived == 2; }));
  }
  // Both slots are taken. A third step, unary or on a stream, is refused
  // while they are still held: had it queued, it would wait for the
  // release and miss its deadline instead.
  v1::StepReply reply;
  grpc::Status s = Step(StepAt(id[2], 1), &reply, /*seconds=*/10);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED) << s.error_message();
  EXPECT_TRUE(absl::StrContains(s.error_message(), "2 steps in flight")) << s.error_message();
  auto ctx = Ctx(10);
  std::unique_ptr<Stream> stream = stub_->Control(ctx.get());
  stream->Write(StepAt(id[2], 1));
  EXPECT_FALSE(stream->Read(&reply));
  s = stream->Finish();
  EXPECT_EQ(s.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED) << s.error_message();
  // Other calls are not steps.
  absl::StatusOr<v1::SessionInfo> info = server_->sessions().Get(id[2]);
  ASSERT_TRUE(info.ok());
  EXPECT_EQ(info->steps(), 0u) << "a refused step changes nothing";
  v1::GetSessionRequest get;
  get.set_session_id(id[2]);
  v1::SessionInfo got;
  EXPECT_TRUE(stub_->GetSession(Ctx().get(), get, &got).ok());
  {
    std::lock_guard<std::mutex> lock(mu);
    EXPECT_EQ(arrived, 2);
    release = true;
  }
  cv.notify_all();
  for (std::thread& t : held) t.join();
  EXPECT_EQ(held_ok.load(), 2);
  ASSERT_TRUE(Step(StepAt(id[2], 1), &reply).ok()) << "slots are freed";
  const std::string text = Metrics();
  EXPECT_EQ(MetricValue(text, "shipctl_requests_shed_total",
                        {"method=\"Step\"", "reason=\"max_inflight_steps\""}),
            1)
      << text;
  EXPECT_EQ(MetricValue(text, "shipctl_requests_shed_total",
                        {"method=\"Control\"", "reason=\"max_inflight_steps\""}),
            1)
      << text;
}

TEST_F(FaultTest, ARequestWhoseDeadlineHasPassedIsDroppedUnprocessed) {
  // The server's clock runs an hour ahead: every deadline has passed by the
  // time a handler looks at it.
  ShipServerOptions options;
  options.deadline_clock = [] { return absl::Now() + absl::Hours(1); };
  Start(options);
  // Without a deadline a call is processed.
  v1::CreateSessionResponse created;
  {
    grpc::ClientContext no_deadline;
    ASSERT_TRUE(stub_->CreateSession(&no_deadline, ValidCreate(), &created).ok());
  }
  const std::string id = created.session_id();

  v1::CreateSessionResponse ignored;
  grpc::Status s = stub_->CreateSession(Ctx().get(), ValidCreate(), &ignored);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::DEADLINE_EXCEEDED) << s.error_message();
  EXPECT_EQ(server_->sessions().size(), 1u) << "the expired create made no session";

  v1::StepReply reply;
  s = Step(StepAt(id, 1), &reply);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::DEADLINE_EXCEEDED) << s.error_message();
  auto ctx = Ctx();
  std::unique_ptr<Stream> stream = stub_->Control(ctx.get());
  stream->Write(StepAt(id, 1));
  EXPECT_FALSE(stream->Read(&reply));
  s = stream->Finish();
  EXPECT_EQ(s.error_code(), grpc::StatusCode::DEADLINE_EXCEEDED) << s.error_message();
  absl::StatusOr<v1::SessionInfo> info = server_->sessions().Get(id);
  ASSERT_TRUE(info.ok());
  EXPECT_EQ(info->steps(), 0u) << "expired steps were not processed";

  {
    grpc::ClientContext no_deadline;
    ASSERT_TRUE(stub_->Step(&no_deadline, StepAt(id, 1), &reply).ok());
  }
  const std::string text = Metrics();
  EXPECT_EQ(MetricValue(text, "shipctl_requests_shed_total",
                        {"method=\"CreateSession\"", "reason=\"deadline_expired\""}),
            1)
      << text;
  EXPECT_EQ(MetricValue(text, "shipctl_requests_shed_total",
                        {"method=\"Step\"", "reason=\"deadline_expired\""}),
            1);
  EXPECT_EQ(MetricValue(text, "shipctl_requests_shed_total",
                        {"method=\"Control\"", "reason=\"deadline_expired\""}),
            1);
  EXPECT_EQ(
      MetricValue(text, "shipctl_rpcs_total", {"code=\"DEADLINE_EXCEEDED\"", "method=\"Step\""}),
      1);
}

}  // namespace
}  // namespace shipctl
