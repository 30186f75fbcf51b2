// Transport security, authentication and session ownership of ship_server,
// in process on 127.0.0.1 port 0: bearer tokens on every ShipControl RPC,
// sessions hidden from other principals (NOT_FOUND), the admin's reach, TLS,
// mTLS (client certificate CN as principal), plaintext to a TLS port, the
// plaintext-on-loopback rule, the client's routing header, and the server
// binary's refusal of a bad tokens file. Certificates are generated at test
// time by scripts/gen-certs.sh (openssl).
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <map>
#include <memory>
#include <mutex>
#include <sstream>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/time/time.h"
#include "gtest/gtest.h"
#include <grpcpp/grpcpp.h>
#include <grpcpp/security/credentials.h>

#include "client/ship_control_client.h"
#include "server/service/auth.h"
#include "server/service/ship_server.h"
#include "shipctl/v1/control_service.grpc.pb.h"
#include "tests/testing/requests.h"

namespace shipctl {
namespace {

constexpr char kAliceToken[] = "alice-token-0123456789";
constexpr char kBobToken[] = "bob-token-0123456789ab";
constexpr char kOpsToken[] = "ops-token-0123456789abc";
constexpr char kWrongToken[] = "wrong-token-0123456789";
constexpr char kTokens[] =
    "# principal tokens for security_service_test\n"
    "alice-token-0123456789 alice\n"
    "bob-token-0123456789ab bob\n"
    "ops-token-0123456789abc ops admin\n";

// A well-formed id that no server holds.
constexpr char kUnknownId[] = "0123456789abcdef0123456789abcdef";

std::string ReadAll(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream out;
  out << in.rdbuf();
  return out.str();
}

using test_support::StraightLineCreate;

v1::StepRequest StepAt(const std::string& id, uint64_t k) {
  return test_support::StepOnLine(id, k, {.y_m = 0.3});
}

v1::UpdateSessionRequest ValidUpdate(const std::string& id) {
  v1::UpdateSessionRequest req;
  req.set_session_id(id);
  req.set_update_bounds(true);
  req.mutable_bounds()->mutable_min()->set_surge_n(-1e5);
  req.mutable_bounds()->mutable_max()->set_surge_n(1e5);
  req.mutable_bounds()->mutable_min()->set_yaw_nm(-1e5);
  req.mutable_bounds()->mutable_max()->set_yaw_nm(1e5);
  return req;
}

ClientOptions Target(const std::string& target) {
  ClientOptions o;
  o.target = target;
  return o;
}

std::string NotFoundMessage(const std::string& id) {
  return absl::StrCat("session \"", id, "\" not found");
}

// A raw stub with a fixed token (none if empty), so that every RPC and its
// exact status code can be checked.
class RawClient {
 public:
  RawClient(std::shared_ptr<grpc::Channel> channel, std::string token)
      : channel_(std::move(channel)),
        stub_(v1::ShipControl::NewStub(channel_)),
        token_(std::move(token)) {}

  std::unique_ptr<grpc::ClientContext> Ctx() const {
    auto ctx = std::make_unique<grpc::ClientContext>();
    ctx->set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(10));
    if (!token_.empty()) ctx->AddMetadata("authorization", "Bearer " + token_);
    return ctx;
  }

  grpc::Status Create(std::string* id = nullptr) {
    v1::CreateSessionResponse resp;
    grpc::Status s = stub_->CreateSession(Ctx().get(), StraightLineCreate(), &resp);
    if (id != nullptr) *id = resp.session_id();
    return s;
  }
  std::string MustCreate() {
    std::string id;
    grpc::Status s = Create(&id);
    EXPECT_TRUE(s.ok()) << s.error_code() << " " << s.error_message();
    return id;
  }
  grpc::Status Step(const std::string& id, uint64_t k) {
    v1::StepReply reply;
    return stub_->Step(Ctx().get(), StepAt(id, k), &reply);
  }
  // One step on a new Control stream; the stream's final status.
  grpc::Status Control(const std::string& id, uint64_t k, bool* got_reply = nullptr) {
    std::unique_ptr<grpc::ClientContext> ctx = Ctx();
    auto stream = stub_->Control(ctx.get());
    stream->Write(StepAt(id, k));
    stream->WritesDone();
    v1::StepReply reply;
    bool replied = false;
    while (stream->Read(&reply)) replied = true;
    if (got_reply != nullptr) *got_reply = replied;
    return stream->Finish();
  }
  grpc::Status Get(const std::string& id, v1::SessionInfo* info = nullptr) {
    v1::GetSessionRequest req;
    req.set_session_id(id);
    v1::SessionInfo local;
    return stub_->GetSession(Ctx().get(), req, info != nullptr ? info : &local);
  }
  grpc::Status List(std::vector<std::string>* ids = nullptr) {
    v1::ListSessionsResponse resp;
    grpc::Status s = stub_->ListSessions(Ctx().get(), v1::ListSessionsRequest(), &resp);
    if (ids != nullptr) {
      ids->clear();
      for (const v1::SessionInfo& info : resp.sessions()) ids->push_back(info.session_id());
    }
    return s;
  }
  std::vector<std::string> MustList() {
    std::vector<std::string> ids;
    grpc::Status s = List(&ids);
    EXPECT_TRUE(s.ok()) << s.error_code() << " " << s.error_message();
    return ids;
  }
  grpc::Status Update(const std::string& id) {
    v1::SessionInfo info;
    return stub_->UpdateSession(Ctx().get(), ValidUpdate(id), &info);
  }
  grpc::Status Close(const std::string& id) {
    v1::CloseSessionRequest req;
    req.set_session_id(id);
    v1::CloseSessionResponse resp;
    return stub_->CloseSession(Ctx().get(), req, &resp);
  }

 private:
  std::shared_ptr<grpc::Channel> channel_;
  std::unique_ptr<v1::ShipControl::Stub> stub_;
  std::string token_;
};

class SecurityServiceTest : public ::testing::Test {
 protected:
  // Certificates: `certs_` (CA, server for localhost/127.0.0.1/::1, clients
  // alice and bob) and `other_` (an unrelated CA and its client alice).
  static void SetUpTestSuite() {
    dir_ = new std::string(absl::StrCat(::testing::TempDir(), "/security_service_test.", getpid()));
    const std::string script = absl::StrCat(SHIPCTL_SOURCE_DIR, "/scripts/gen-certs.sh");
    for (const char* sub : {"certs", "other"}) {
      const std::string cmd =
          absl::StrCat("bash '", script, "' '", *dir_, "/", sub, "' alice bob 2>/dev/null");
      ASSERT_EQ(std::system(cmd.c_str()), 0) << cmd;
    }
    std::ofstream(absl::StrCat(*dir_, "/tokens.txt")) << kTokens;
  }
  static void TearDownTestSuite() {
    std::system(absl::StrCat("rm -rf '", *dir_, "'").c_str());
    delete dir_;
    dir_ = nullptr;
  }

  static std::string Cert(const std::string& name) { return absl::StrCat(*dir_, "/certs/", name); }
  static std::string Other(const std::string& name) { return absl::StrCat(*dir_, "/other/", name); }

  static std::shared_ptr<const Authenticator> TokenAuth() {
    absl::StatusOr<TokenTable> table = TokenTable::Load(absl::StrCat(*dir_, "/tokens.txt"));
    EXPECT_TRUE(table.ok()) << table.status();
    AuthenticatorOptions options;
    options.tokens = std::make_shared<const TokenTable>(*std::move(table));
    return std::make_shared<const Authenticator>(options);
  }

  static std::shared_ptr<grpc::ServerCredentials> ServerTls(bool require_client_cert) {
    absl::StatusOr<std::shared_ptr<grpc::ServerCredentials>> creds = MakeServerTlsCredentials(
        Cert("server.pem"), Cert("server.key"), require_client_cert ? Cert("ca.pem") : "");
    EXPECT_TRUE(creds.ok()) << creds.status();
    return creds.ok() ? *creds : nullptr;
  }

  void Start(ShipServerOptions options) {
    server_.reset();
    if (options.listen == ShipServerOptions().listen) options.listen = "127.0.0.1:0";
    absl::StatusOr<std::unique_ptr<ShipServer>> server = ShipServer::Start(options);
    ASSERT_TRUE(server.ok()) << server.status();
    server_ = *std::move(server);
  }
  void StartWithTokens(bool tls = false) {
    ShipServerOptions options;
    options.authenticator = TokenAuth();
    if (tls) options.credentials = ServerTls(false);
    Start(options);
  }

  std::shared_ptr<grpc::Channel> PlainChannel() const {
    return grpc::CreateChannel(server_->address(), grpc::InsecureChannelCredentials());
  }
  // `client` names a certificate pair in `certs_` ("" = none); `ca` the roots.
  std::shared_ptr<grpc::Channel> TlsChannel(const std::string& client = "",
                                            const std::string& ca = Cert("ca.pem"),
                                            const std::string& key_dir = "") const {
    grpc::SslCredentialsOptions ssl;
    ssl.pem_root_certs = ReadAll(ca);
    if (!client.empty()) {
      const std::string dir = key_dir.empty() ? absl::StrCat(*dir_, "/certs/") : key_dir;
      ssl.pem_cert_chain = ReadAll(absl::StrCat(dir, "client-", client, ".pem"));
      ssl.pem_private_key = ReadAll(absl::StrCat(dir, "client-", client, ".key"));
    }
    grpc::ChannelArguments args;
    args.SetSslTargetNameOverride("localhost");
    return grpc::CreateCustomChannel(server_->address(), grpc::SslCredentials(ssl), args);
  }

  // The session's step count, read in process (no ownership check).
  uint64_t Steps(const std::string& id) {
    absl::StatusOr<v1::SessionInfo> info = server_->sessions().Get(id);
    EXPECT_TRUE(info.ok()) << info.status();
    return info.ok() ? info->steps() : 0;
  }

  static std::string* dir_;
  std::unique_ptr<ShipServer> server_;
};

std::string* SecurityServiceTest::dir_ = nullptr;

#define EXPECT_CODE(status, code)                                           \
  do {                                                                      \
    const grpc::Status s_ = (status);                                       \
    EXPECT_EQ(s_.error_code(), grpc::StatusCode::code)                      \
        << #status << ": " << s_.error_code() << " " << s_.error_message(); \
  } while (0)

// ------------------------------------------------------------ tokens

TEST_F(SecurityServiceTest, EveryShipControlRpcWithoutAValidTokenIsUnauthenticated) {
  StartWithTokens();
  RawClient alice(PlainChannel(), kAliceToken);
  const std::string id = alice.MustCreate();
  ASSERT_TRUE(alice.Step(id, 1).ok());

  for (const std::string& token : {std::string(), std::string(kWrongToken)}) {
    SCOPED_TRACE(token.empty() ? "no token" : "wrong token");
    RawClient bad(PlainChannel(), token);
    EXPECT_CODE(bad.Create(), UNAUTHENTICATED);
    EXPECT_CODE(bad.Step(id, 2), UNAUTHENTICATED);
    bool replied = true;
    EXPECT_CODE(bad.Control(id, 2, &replied), UNAUTHENTICATED);
    EXPECT_FALSE(replied);
    EXPECT_CODE(bad.Get(id), UNAUTHENTICATED);
    EXPECT_CODE(bad.List(), UNAUTHENTICATED);
    EXPECT_CODE(bad.Update(id), UNAUTHENTICATED);
    EXPECT_CODE(bad.Close(id), UNAUTHENTICATED);
  }
  // A token under another scheme, or a second authorization entry, is no token.
  for (const std::vector<std::string>& headers :
       {std::vector<std::string>{absl::StrCat("Basic ", kAliceToken)},
        std::vector<std::string>{absl::StrCat("Bearer ", kAliceToken),
                                 absl::StrCat("Bearer ", kBobToken)}}) {
    grpc::ClientContext ctx;
    for (const std::string& h : headers) ctx.AddMetadata("authorization", h);
    v1::ListSessionsResponse resp;
    EXPECT_CODE(v1::ShipControl::NewStub(PlainChannel())
                    ->ListSessions(&ctx, v1::ListSessionsRequest(), &resp),
                UNAUTHENTICATED);
  }

  // Nothing was created, stepped or closed by the rejected calls.
  EXPECT_EQ(server_->sessions().size(), 1u);
  EXPECT_EQ(Steps(id), 1u);
  EXPECT_TRUE(alice.Step(id, 2).ok());

  // Health stays open, for probes without a token.
  absl::StatusOr<std::unique_ptr<ShipControlClient>> probe =
      ShipControlClient::Connect(Target(server_->address()));
  ASSERT_TRUE(probe.ok()) << probe.status();
  absl::StatusOr<std::string> health = (*probe)->HealthCheck();
  ASSERT_TRUE(health.ok()) << health.status();
  EXPECT_EQ(*health, "SERVING");
}

// ------------------------------------------------------------ ownership

TEST_F(SecurityServiceTest, AnotherPrincipalsSessionIsNotFoundOnEveryPerSessionRpc) {
  StartWithTokens();
  RawClient alice(PlainChannel(), kAliceToken);
  RawClient bob(PlainChannel(), kBobToken);
  const std::string a = alice.MustCreate();
  ASSERT_TRUE(alice.Step(a, 1).ok());
  const std::string b = bob.MustCreate();

  v1::SessionInfo info;
  ASSERT_TRUE(alice.Get(a, &info).ok());
  EXPECT_EQ(info.owner(), "alice");

  // Bob on alice's session gets exactly what he gets for an id nobody holds.
  for (const std::string& id : {a, std::string(kUnknownId)}) {
    SCOPED_TRACE(id == a ? "alice's session" : "unknown id");
    const std::string want = NotFoundMessage(id);
    for (const grpc::Status& s :
         {bob.Step(id, 2), bob.Control(id, 2), bob.Get(id), bob.Update(id), bob.Close(id)}) {
      EXPECT_EQ(s.error_code(), grpc::StatusCode::NOT_FOUND) << s.error_message();
      EXPECT_EQ(s.error_message(), want);
    }
  }
  EXPECT_EQ(bob.MustList(), std::vector<std::string>{b});
  EXPECT_EQ(alice.MustList(), std::vector<std::string>{a});

  // Alice's session is as she left it, and still hers.
  EXPECT_EQ(Steps(a), 1u);
  EXPECT_TRUE(alice.Step(a, 2).ok());
  EXPECT_TRUE(alice.Update(a).ok());
  bool replied = false;
  EXPECT_TRUE(alice.Control(a, 3, &replied).ok());
  EXPECT_TRUE(replied);
  // And alice cannot touch bob's.
  EXPECT_CODE(alice.Step(b, 1), NOT_FOUND);
  EXPECT_CODE(alice.Close(b), NOT_FOUND);
  EXPECT_TRUE(bob.Close(b).ok());
  EXPECT_TRUE(alice.Close(a).ok());
}

// A Control stream acts for its caller on every message: a step on someone
// else's session ends it with NOT_FOUND, after the caller's own steps worked.
TEST_F(SecurityServiceTest, ControlStreamChecksOwnershipPerMessage) {
  StartWithTokens();
  RawClient alice(PlainChannel(), kAliceToken);
  RawClient bob(PlainChannel(), kBobToken);
  const std::string a = alice.MustCreate();
  const std::string b = bob.MustCreate();

  grpc::ClientContext ctx;
  ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(10));
  ctx.AddMetadata("authorization", absl::StrCat("Bearer ", kBobToken));
  auto stream = v1::ShipControl::NewStub(PlainChannel())->Control(&ctx);
  v1::StepReply reply;
  ASSERT_TRUE(stream->Write(StepAt(b, 1)));
  ASSERT_TRUE(stream->Read(&reply));
  EXPECT_EQ(reply.session_id(), b);
  stream->Write(StepAt(a, 1));
  EXPECT_FALSE(stream->Read(&reply));
  const grpc::Status s = stream->Finish();
  EXPECT_EQ(s.error_code(), grpc::StatusCode::NOT_FOUND) << s.error_message();
  EXPECT_EQ(s.error_message(), NotFoundMessage(a));
  EXPECT_EQ(Steps(a), 0u);
}

TEST_F(SecurityServiceTest, AdminListsGetsAndClosesEverySessionButDoesNotSteerThem) {
  StartWithTokens();
  RawClient alice(PlainChannel(), kAliceToken);
  RawClient bob(PlainChannel(), kBobToken);
  RawClient ops(PlainChannel(), kOpsToken);
  const std::string a = alice.MustCreate();
  const std::string b = bob.MustCreate();
  const std::string own = ops.MustCreate();

  EXPECT_EQ(ops.MustList(), (std::vector<std::string>{a, b, own}));  // oldest first
  v1::SessionInfo info;
  ASSERT_TRUE(ops.Get(b, &info).ok());
  EXPECT_EQ(info.owner(), "bob");
  // Steering stays with the owner.
  EXPECT_CODE(ops.Step(a, 1), NOT_FOUND);
  EXPECT_CODE(ops.Control(a, 1), NOT_FOUND);
  EXPECT_CODE(ops.Update(a), NOT_FOUND);
  EXPECT_TRUE(ops.Step(own, 1).ok());
  // Other principals do not see the admin's session.
  EXPECT_CODE(alice.Get(own), NOT_FOUND);

  EXPECT_TRUE(ops.Close(a).ok());
  EXPECT_TRUE(ops.Close(b).ok());
  EXPECT_TRUE(alice.MustList().empty());
  EXPECT_TRUE(bob.MustList().empty());
  EXPECT_CODE(alice.Step(a, 1), NOT_FOUND);
  EXPECT_EQ(ops.MustList(), std::vector<std::string>{own});
}

// Without a tokens file everyone is the anonymous principal and sees
// everything, as before authentication existed.
TEST_F(SecurityServiceTest, WithoutAuthenticationEveryoneSharesTheAnonymousPrincipal) {
  Start(ShipServerOptions{});
  RawClient one(PlainChannel(), "");
  RawClient two(PlainChannel(), kWrongToken);  // a token is ignored
  const std::string id = one.MustCreate();
  v1::SessionInfo info;
  ASSERT_TRUE(two.Get(id, &info).ok());
  EXPECT_EQ(info.owner(), "");
  EXPECT_TRUE(two.Step(id, 1).ok());
  EXPECT_EQ(two.MustList(), std::vector<std::string>{id});
  EXPECT_TRUE(two.Close(id).ok());
}

// ------------------------------------------------------------ TLS

TEST_F(SecurityServiceTest, TlsWithTokensWorksThroughTheClientLibrary) {
  StartWithTokens(/*tls=*/true);
  for (const std::string& server_name : {std::string("localhost"), std::string()}) {
    SCOPED_TRACE(server_name.empty() ? "by IP SAN" : "server name override");
    ClientOptions o;
    o.target = server_->address();  // 127.0.0.1:PORT: in the certificate's SANs
    o.tls_ca_file = Cert("ca.pem");
    o.tls_server_name = server_name;
    o.token = kAliceToken;
    o.max_retries = 0;
    absl::StatusOr<std::unique_ptr<ShipControlClient>> client = ShipControlClient::Connect(o);
    ASSERT_TRUE(client.ok()) << client.status();
    absl::StatusOr<v1::CreateSessionResponse> created = (*client)->CreateSession(StraightLineCreate());
    ASSERT_TRUE(created.ok()) << created.status();
    const std::string id = created->session_id();
    absl::StatusOr<v1::StepReply> reply = (*client)->Step(StepAt(id, 1));
    ASSERT_TRUE(reply.ok()) << reply.status();
    std::unique_ptr<ControlStream> stream = (*client)->OpenStream();
    reply = stream->Step(StepAt(id, 2));
    ASSERT_TRUE(reply.ok()) << reply.status();
    EXPECT_TRUE(stream->Close().ok());
    absl::StatusOr<v1::SessionInfo> info = (*client)->GetSession(id);
    ASSERT_TRUE(info.ok()) << info.status();
    EXPECT_EQ(info->owner(), "alice");
    EXPECT_EQ(info->steps(), 2u);
    EXPECT_TRUE((*client)->CloseSession(id).ok());
  }
}

TEST_F(SecurityServiceTest, PlaintextClientToATlsPortIsUnavailable) {
  StartWithTokens(/*tls=*/true);
  RawClient plain(PlainChannel(), kAliceToken);
  EXPECT_CODE(plain.Create(), UNAVAILABLE);
  EXPECT_CODE(plain.List(), UNAVAILABLE);
  EXPECT_EQ(server_->sessions().size(), 0u);
}

TEST_F(SecurityServiceTest, ClientTrustingAnotherCaIsUnavailable) {
  StartWithTokens(/*tls=*/true);
  RawClient wrong_ca(TlsChannel("", Other("ca.pem")), kAliceToken);
  EXPECT_CODE(wrong_ca.List(), UNAVAILABLE);
  RawClient right_ca(TlsChannel(), kAliceToken);
  EXPECT_TRUE(right_ca.List().ok());
}

TEST_F(SecurityServiceTest, MutualTlsNeedsAClientCertificateAndNamesThePrincipal) {
  ShipServerOptions options;
  options.credentials = ServerTls(/*require_client_cert=*/true);
  AuthenticatorOptions auth;
  auth.client_cert_principal = true;
  options.authenticator = std::make_shared<const Authenticator>(auth);
  Start(options);

  RawClient alice(TlsChannel("alice"), "");
  const std::string a = alice.MustCreate();
  v1::SessionInfo info;
  ASSERT_TRUE(alice.Get(a, &info).ok());
  EXPECT_EQ(info.owner(), "alice");  // the certificate's CN

  RawClient bob(TlsChannel("bob"), "");
  EXPECT_CODE(bob.Get(a), NOT_FOUND);
  EXPECT_TRUE(bob.MustList().empty());

  // No client certificate, or one from another CA: the handshake fails.
  RawClient anonymous(TlsChannel(""), "");
  EXPECT_CODE(anonymous.List(), UNAVAILABLE);
  RawClient stranger(TlsChannel("alice", Cert("ca.pem"), Other("")), "");
  EXPECT_CODE(stranger.List(), UNAVAILABLE);
  EXPECT_CODE(RawClient(PlainChannel(), "").List(), UNAVAILABLE);

  // The client library's mTLS options.
  ClientOptions o;
  o.target = server_->address();
  o.tls_ca_file = Cert("ca.pem");
  o.tls_cert_file = Cert("client-alice.pem");
  o.tls_key_file = Cert("client-alice.key");
  o.tls_server_name = "localhost";
  o.max_retries = 0;
  absl::StatusOr<std::unique_ptr<ShipControlClient>> client = ShipControlClient::Connect(o);
  ASSERT_TRUE(client.ok()) << client.status();
  absl::StatusOr<v1::ListSessionsResponse> listed = (*client)->ListSessions();
  ASSERT_TRUE(listed.ok()) << listed.status();
  ASSERT_EQ(listed->sessions_size(), 1);
  EXPECT_EQ(listed->sessions(0).session_id(), a);
}

// With tokens and mTLS both on, the certificate gates the connection and the
// token names the principal.
TEST_F(SecurityServiceTest, MutualTlsWithTokensTakesThePrincipalFromTheToken) {
  ShipServerOptions options;
  options.credentials = ServerTls(/*require_client_cert=*/true);
  options.authenticator = TokenAuth();
  Start(options);
  RawClient bob_with_alice_cert(TlsChannel("alice"), kBobToken);
  const std::string id = bob_with_alice_cert.MustCreate();
  v1::SessionInfo info;
  ASSERT_TRUE(bob_with_alice_cert.Get(id, &info).ok());
  EXPECT_EQ(info.owner(), "bob");
  EXPECT_CODE(RawClient(TlsChannel("alice"), "").List(), UNAUTHENTICATED);
}

TEST_F(SecurityServiceTest, PlaintextOnlyOnLoopbackOrUnixUnlessAllowedTlsAnywhere) {
  ShipServerOptions options;
  options.listen = "0.0.0.0:0";
  absl::StatusOr<std::unique_ptr<ShipServer>> server = ShipServer::Start(options);
  EXPECT_EQ(server.status().code(), absl::StatusCode::kFailedPrecondition) << server.status();
  EXPECT_TRUE(absl::StrContains(server.status().message(), "--allow_insecure_remote"));

  options.allow_insecure_remote = true;
  server = ShipServer::Start(options);
  ASSERT_TRUE(server.ok()) << server.status();
  EXPECT_TRUE((*server)->plaintext_remote());
  server->reset();

  options.allow_insecure_remote = false;
  options.credentials = ServerTls(false);
  server = ShipServer::Start(options);
  ASSERT_TRUE(server.ok()) << server.status();
  EXPECT_FALSE((*server)->plaintext_remote());
  server->reset();

  options.credentials = nullptr;
  options.listen = absl::StrCat("unix:", *dir_, "/ship.sock");
  server = ShipServer::Start(options);
  ASSERT_TRUE(server.ok()) << server.status();
  EXPECT_FALSE((*server)->plaintext_remote());
}

TEST_F(SecurityServiceTest, ClientLibraryRejectsInconsistentTlsOptions) {
  ClientOptions o;
  o.target = "127.0.0.1:1";
  o.tls_cert_file = Cert("client-alice.pem");  // no key
  o.tls_ca_file = Cert("ca.pem");
  EXPECT_EQ(ShipControlClient::Connect(o).status().code(), absl::StatusCode::kInvalidArgument);
  o.tls_key_file = Cert("client-alice.key");
  o.tls_ca_file = "";  // client cert without TLS
  EXPECT_EQ(ShipControlClient::Connect(o).status().code(), absl::StatusCode::kInvalidArgument);
  o = Target("127.0.0.1:1");
  o.tls_server_name = "localhost";
  EXPECT_EQ(ShipControlClient::Connect(o).status().code(), absl::StatusCode::kInvalidArgument);
  o.tls_ca_file = Cert("missing.pem");
  EXPECT_EQ(ShipControlClient::Connect(o).status().code(), absl::StatusCode::kNotFound);
  o.tls_ca_file = Cert("ca.pem");
  o.tls_cert_file = Cert("missing.pem");
  o.tls_key_file = Cert("missing.key");
  EXPECT_EQ(ShipControlClient::Connect(o).status().code(), absl::StatusCode::kNotFound);
}

// ------------------------------------------------------------ routing header

// Records the x-shipctl-session header each RPC arrives with.
class HeaderRecorder final : public v1::ShipControl::Service {
 public:
  std::map<std::string, std::vector<std::string>> seen() {
    std::lock_guard<std::mutex> lock(mu_);
    return seen_;
  }

  grpc::Status CreateSession(grpc::ServerContext* c, const v1::CreateSessionRequest*,
                             v1::CreateSessionResponse* r) override {
    Record("Create", c);
    r->set_session_id("s-created");
    return grpc::Status::OK;
  }
  grpc::Status Step(grpc::ServerContext* c, const v1::StepRequest* q, v1::StepReply* r) override {
    Record("Step", c);
    r->set_session_id(q->session_id());
    return grpc::Status::OK;
  }
  grpc::Status Control(grpc::ServerContext* c,
                       grpc::ServerReaderWriter<v1::StepReply, v1::StepRequest>* s) override {
    Record("Control", c);
    v1::StepRequest q;
    while (s->Read(&q)) {
      v1::StepReply r;
      r.set_session_id(q.session_id());
      r.set_seq(q.seq());
      s->Write(r);
    }
    return grpc::Status::OK;
  }
  grpc::Status GetSession(grpc::ServerContext* c, const v1::GetSessionRequest*,
                          v1::SessionInfo*) override {
    Record("Get", c);
    return grpc::Status::OK;
  }
  grpc::Status ListSessions(grpc::ServerContext* c, const v1::ListSessionsRequest*,
                            v1::ListSessionsResponse*) override {
    Record("List", c);
    return grpc::Status::OK;
  }
  grpc::Status UpdateSession(grpc::ServerContext* c, const v1::UpdateSessionRequest*,
                             v1::SessionInfo*) override {
    Record("Update", c);
    return grpc::Status::OK;
  }
  grpc::Status CloseSession(grpc::ServerContext* c, const v1::CloseSessionRequest*,
                            v1::CloseSessionResponse*) override {
    Record("Close", c);
    return grpc::Status::OK;
  }

 private:
  void Record(const std::string& rpc, grpc::ServerContext* c) {
    std::lock_guard<std::mutex> lock(mu_);
    std::vector<std::string>& values = seen_[rpc];
    const auto range = c->client_metadata().equal_range(kSessionHeader);
    if (range.first == range.second) values.push_back("(none)");
    for (auto it = range.first; it != range.second; ++it) {
      values.emplace_back(it->second.data(), it->second.size());
    }
  }

  std::mutex mu_;
  std::map<std::string, std::vector<std::string>> seen_;
};

TEST(SessionHeaderServiceTest, ClientSendsTheSessionIdOnEveryPerSessionCall) {
  HeaderRecorder recorder;
  grpc::ServerBuilder builder;
  int port = 0;
  builder.AddListeningPort("127.0.0.1:0", grpc::InsecureServerCredentials(), &port);
  builder.RegisterService(&recorder);
  std::unique_ptr<grpc::Server> server = builder.BuildAndStart();
  ASSERT_NE(server, nullptr);

  absl::StatusOr<std::unique_ptr<ShipControlClient>> client =
      ShipControlClient::Connect(Target(absl::StrCat("127.0.0.1:", port)));
  ASSERT_TRUE(client.ok()) << client.status();
  ShipControlClient& c = **client;
  ASSERT_TRUE(c.CreateSession(StraightLineCreate()).ok());
  ASSERT_TRUE(c.ListSessions().ok());
  ASSERT_TRUE(c.Step(StepAt("s-1", 1)).ok());
  ASSERT_TRUE(c.GetSession("s-2").ok());
  ASSERT_TRUE(c.UpdateSession(ValidUpdate("s-3")).ok());
  ASSERT_TRUE(c.CloseSession("s-4").ok());
  std::unique_ptr<ControlStream> stream = c.OpenStream();
  ASSERT_TRUE(stream->Step(StepAt("s-5", 1)).ok());
  ASSERT_TRUE(stream->Step(StepAt("s-6", 2)).ok());  // same stream: header of its opener
  ASSERT_TRUE(stream->Close().ok());

  const std::map<std::string, std::vector<std::string>> want = {
      {"Create", {"(none)"}}, {"List", {"(none)"}}, {"Step", {"s-1"}},   {"Get", {"s-2"}},
      {"Update", {"s-3"}},    {"Close", {"s-4"}},   {"Control", {"s-5"}}};
  EXPECT_EQ(recorder.seen(), want);
  server->Shutdown(std::chrono::system_clock::now());
}

// ------------------------------------------------------------ the binary

#ifdef SHIPCTL_SHIP_SERVER_BIN
// Runs ship_server with `args` (bounded by `timeout`); its exit code, stderr in `log`.
int RunServer(const std::string& args, std::string* log) {
  const std::string log_path =
      absl::StrCat(::testing::TempDir(), "/security_service_test.server.", getpid(), ".log");
  const std::string cmd = absl::StrCat("timeout 20 ", SHIPCTL_SHIP_SERVER_BIN,
                                       " --listen=127.0.0.1:0 ", args, " 2>", log_path);
  const int status = std::system(cmd.c_str());
  *log = ReadAll(log_path);
  std::remove(log_path.c_str());
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

TEST_F(SecurityServiceTest, ServerBinaryRefusesABadTokensFileNamingFileAndLine) {
  const std::string bad = absl::StrCat(*dir_, "/bad-tokens.txt");
  std::ofstream(bad) << "# ok\nalice-token-0123456789 alice\nbob-token-0123456789ab bob root\n";
  std::string log;
  EXPECT_EQ(RunServer(absl::StrCat("--tokens_file=", bad), &log), 1);
  EXPECT_TRUE(absl::StrContains(log, absl::StrCat(bad, ":3: third field must be 'admin'"))) << log;
  EXPECT_EQ(std::count(log.begin(), log.end(), '\n'), 1) << log;

  EXPECT_EQ(RunServer(absl::StrCat("--tokens_file=", *dir_, "/missing.txt"), &log), 1);
  EXPECT_TRUE(absl::StrContains(log, "cannot read tokens file")) << log;
  EXPECT_EQ(RunServer(absl::StrCat("--tls_cert=", Cert("server.pem")), &log), 2);
  EXPECT_TRUE(absl::StrContains(log, "--tls_cert and --tls_key go together")) << log;
  EXPECT_EQ(RunServer(absl::StrCat("--tls_client_ca=", Cert("ca.pem")), &log), 2);
  EXPECT_TRUE(absl::StrContains(log, "--tls_client_ca needs --tls_cert")) << log;
}
#endif

}  // namespace
}  // namespace shipctl
