// The TSan canary: proves that tests/tsan.supp, which hides the reports
// Debian's uninstrumented gRPC, protobuf and abseil cause, does not also hide
// races in our code. A ShipControl callback service (the API every RPC of
// ship_server uses) whose GetSession handler bumps a counter, four client
// threads calling it. "race": the counter is unguarded, TSan must report it
// (in RacyBump); "clean": it is guarded by a std::mutex, TSan must stay quiet.
// Run by tests/cmake/tsan_canary.cmake in TSan builds only.
#include <cstdio>
#include <cstring>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include <grpcpp/grpcpp.h>

#include "shipctl/v1/control_service.grpc.pb.h"

namespace {

long counter = 0;
std::mutex counter_mu;
bool guarded = true;

// Not inlined, so that TSan names it in the report.
__attribute__((noinline)) void RacyBump() { ++counter; }

void Bump() {
  if (guarded) {
    std::lock_guard<std::mutex> lock(counter_mu);
    ++counter;
  } else {
    RacyBump();
  }
}

class CanaryService final : public shipctl::v1::ShipControl::CallbackService {
  grpc::ServerUnaryReactor* GetSession(grpc::CallbackServerContext* context,
                                       const shipctl::v1::GetSessionRequest* /*request*/,
                                       shipctl::v1::SessionInfo* reply) override {
    Bump();
    reply->set_session_id("canary");
    grpc::ServerUnaryReactor* reactor = context->DefaultReactor();
    reactor->Finish(grpc::Status::OK);
    return reactor;
  }
};

}  // namespace

int main(int argc, char** argv) {
  if (argc != 2 || (std::strcmp(argv[1], "race") != 0 && std::strcmp(argv[1], "clean") != 0)) {
    std::fprintf(stderr, "usage: tsan_canary race|clean\n");
    return 2;
  }
  guarded = std::strcmp(argv[1], "clean") == 0;
  grpc::EnableDefaultHealthCheckService(true);  // as ship_server
  CanaryService service;
  int port = 0;
  grpc::ServerBuilder builder;
  builder.AddListeningPort("127.0.0.1:0", grpc::InsecureServerCredentials(), &port);
  builder.RegisterService(&service);
  std::unique_ptr<grpc::Server> server = builder.BuildAndStart();
  if (server == nullptr || port == 0) {
    std::fprintf(stderr, "tsan_canary: cannot listen\n");
    return 1;
  }
  auto channel =
      grpc::CreateChannel("127.0.0.1:" + std::to_string(port), grpc::InsecureChannelCredentials());
  auto stub = shipctl::v1::ShipControl::NewStub(channel);
  std::vector<std::thread> clients;
  int failures = 0;
  std::mutex failures_mu;
  for (int c = 0; c < 4; ++c) {
    clients.emplace_back([&] {
      for (int i = 0; i < 200; ++i) {
        grpc::ClientContext context;
        shipctl::v1::GetSessionRequest request;
        shipctl::v1::SessionInfo reply;
        if (!stub->GetSession(&context, request, &reply).ok()) {
          std::lock_guard<std::mutex> lock(failures_mu);
          ++failures;
        }
      }
    });
  }
  for (std::thread& t : clients) t.join();
  server->Shutdown();
  long total;
  {
    std::lock_guard<std::mutex> lock(counter_mu);
    total = counter;
  }
  std::printf("tsan_canary %s: %ld calls counted, %d failed\n", argv[1], total, failures);
  return failures == 0 ? 0 : 1;
}
