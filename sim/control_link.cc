#include "sim/control_link.h"

#include "client/ship_control_client.h"
#include "session/session.h"

namespace shipctl::sim {
namespace {

class InProcessLink : public ControlLink {
 public:
  absl::StatusOr<shipctl::v1::CreateSessionResponse> CreateSession(
      const shipctl::v1::CreateSessionRequest& request) override {
    absl::StatusOr<std::unique_ptr<Session>> s = Session::Create(request);
    if (!s.ok()) return s.status();
    session_ = *std::move(s);
    shipctl::v1::CreateSessionResponse response;
    response.set_session_id("in-process");
    *response.mutable_effective_config() = session_->effective_config();
    return response;
  }
  absl::StatusOr<shipctl::v1::StepReply> Step(shipctl::v1::StepRequest& request) override {
    if (session_ == nullptr) return absl::FailedPreconditionError("no session");
    request.set_session_id("in-process");
    return session_->Step(request);
  }
  absl::Status CloseSession() override {
    session_.reset();
    return absl::OkStatus();
  }
  bool remote() const override { return false; }

 private:
  std::unique_ptr<Session> session_;
};

class RemoteLink : public ControlLink {
 public:
  explicit RemoteLink(std::unique_ptr<ShipControlClient> client) : client_(std::move(client)) {}

  absl::StatusOr<shipctl::v1::CreateSessionResponse> CreateSession(
      const shipctl::v1::CreateSessionRequest& request) override {
    absl::StatusOr<shipctl::v1::CreateSessionResponse> r = client_->CreateSession(request);
    if (!r.ok()) return r.status();
    session_id_ = r->session_id();
    stream_ = client_->OpenStream();
    return r;
  }
  absl::StatusOr<shipctl::v1::StepReply> Step(shipctl::v1::StepRequest& request) override {
    if (stream_ == nullptr) return absl::FailedPreconditionError("no session");
    request.set_session_id(session_id_);
    return stream_->Step(request);
  }
  absl::Status CloseSession() override {
    if (stream_ == nullptr) return absl::OkStatus();
    absl::Status s = stream_->Close();
    stream_.reset();
    absl::Status c = client_->CloseSession(session_id_);
    return s.ok() ? c : s;
  }
  bool remote() const override { return true; }

 private:
  std::unique_ptr<ShipControlClient> client_;
  std::unique_ptr<ControlStream> stream_;
  std::string session_id_;
};

}  // namespace

std::unique_ptr<ControlLink> MakeInProcessLink() { return std::make_unique<InProcessLink>(); }

absl::StatusOr<std::unique_ptr<ControlLink>> MakeRemoteLink(const ClientOptions& options) {
  absl::StatusOr<std::unique_ptr<ShipControlClient>> client = ShipControlClient::Connect(options);
  if (!client.ok()) return client.status();
  return std::unique_ptr<ControlLink>(new RemoteLink(*std::move(client)));
}

}  // namespace shipctl::sim
