// mTLS without bearer tokens takes the principal from the client
// certificate: its CN, else its URI SAN, else its DNS SAN. A certificate with
// none of them is refused (UNAUTHENTICATED): it must never get the anonymous
// principal "", which owns the sessions of unauthenticated servers (and
// their state files). Certificates are made at test time with
// scripts/gen-certs.sh and the openssl CLI.
#include <unistd.h>

#include <cstdlib>
#include <fstream>
#include <memory>
#include <sstream>
#include <string>

#include "absl/strings/str_cat.h"
#include "gtest/gtest.h"
#include <grpcpp/grpcpp.h>
#include <grpcpp/security/credentials.h>

#include "server/service/auth.h"
#include "server/service/ship_server.h"
#include "shipctl/v1/control_service.grpc.pb.h"
#include "tests/testing/requests.h"

namespace shipctl {
namespace {

std::string ReadAll(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream out;
  out << in.rdbuf();
  return out.str();
}

using test_support::StraightLineCreate;

class MtlsIdentityTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new std::string(absl::StrCat(::testing::TempDir(), "/mtls_identity_test.", getpid()));
    const std::string script = absl::StrCat(SHIPCTL_SOURCE_DIR, "/scripts/gen-certs.sh");
    std::string cmd = absl::StrCat("bash '", script, "' '", *dir_, "' alice 2>/dev/null");
    ASSERT_EQ(std::system(cmd.c_str()), 0) << cmd;
    // Client certificates without a CN, signed by the same CA.
    Leaf("uri", "subjectAltName=URI:spiffe://ships.test/carol");
    Leaf("dns", "subjectAltName=DNS:dave.ships.test");
    Leaf("none", "");
  }
  static void TearDownTestSuite() {
    std::system(absl::StrCat("rm -rf '", *dir_, "'").c_str());
    delete dir_;
    dir_ = nullptr;
  }

  // DIR/client-NAME.{pem,key}: subject "O=shipctl test" (no CN), the given
  // extra extension lines.
  static void Leaf(const std::string& name, const std::string& extra) {
    const std::string d = *dir_;
    std::ofstream(absl::StrCat(d, "/", name, ".ext"))
        << "basicConstraints=critical,CA:FALSE\n"
        << "keyUsage=critical,digitalSignature,keyEncipherment\n"
        << "extendedKeyUsage=clientAuth\n"
        << extra << "\n";
    const std::string cmd = absl::StrCat(
        "cd '", d, "' && openssl req -new -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes",
        " -keyout client-", name, ".key -out ", name, ".csr -subj '/O=shipctl test' 2>/dev/null",
        " && openssl x509 -req -in ", name, ".csr -CA ca.pem -CAkey ca.key -set_serial 0x",
        name == "uri"   ? "1001"
        : name == "dns" ? "1002"
                        : "1003",
        " -days 30 -extfile ", name, ".ext -out client-", name, ".pem 2>/dev/null");
    ASSERT_EQ(std::system(cmd.c_str()), 0) << cmd;
  }

  void SetUp() override {
    ShipServerOptions options;
    options.listen = "127.0.0.1:0";
    absl::StatusOr<std::shared_ptr<grpc::ServerCredentials>> creds =
        MakeServerTlsCredentials(Path("server.pem"), Path("server.key"), Path("ca.pem"));
    ASSERT_TRUE(creds.ok()) << creds.status();
    options.credentials = *creds;
    AuthenticatorOptions auth;
    auth.client_cert_principal = true;
    options.authenticator = std::make_shared<const Authenticator>(auth);
    absl::StatusOr<std::unique_ptr<ShipServer>> server = ShipServer::Start(options);
    ASSERT_TRUE(server.ok()) << server.status();
    server_ = *std::move(server);
  }

  static std::string Path(const std::string& name) { return absl::StrCat(*dir_, "/", name); }

  std::unique_ptr<v1::ShipControl::Stub> Stub(const std::string& client) const {
    grpc::SslCredentialsOptions ssl;
    ssl.pem_root_certs = ReadAll(Path("ca.pem"));
    ssl.pem_cert_chain = ReadAll(Path(absl::StrCat("client-", client, ".pem")));
    ssl.pem_private_key = ReadAll(Path(absl::StrCat("client-", client, ".key")));
    grpc::ChannelArguments args;
    args.SetSslTargetNameOverride("localhost");
    return v1::ShipControl::NewStub(
        grpc::CreateCustomChannel(server_->address(), grpc::SslCredentials(ssl), args));
  }

  // Creates a session as `client` and returns its owner ("" and the status
  // when refused).
  grpc::Status CreateAs(const std::string& client, std::string* owner) {
    auto stub = Stub(client);
    grpc::ClientContext ctx;
    ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(20));
    v1::CreateSessionResponse created;
    grpc::Status s = stub->CreateSession(&ctx, StraightLineCreate(), &created);
    owner->clear();
    if (!s.ok()) return s;
    absl::StatusOr<v1::SessionInfo> info = server_->sessions().Get(created.session_id());
    EXPECT_TRUE(info.ok()) << info.status();
    if (info.ok()) *owner = info->owner();
    return s;
  }

  static std::string* dir_;
  std::unique_ptr<ShipServer> server_;
};

std::string* MtlsIdentityTest::dir_ = nullptr;

TEST_F(MtlsIdentityTest, TheCommonNameComesFirst) {
  std::string owner;
  const grpc::Status s = CreateAs("alice", &owner);
  ASSERT_TRUE(s.ok()) << s.error_message();
  EXPECT_EQ(owner, "alice");
}

TEST_F(MtlsIdentityTest, WithoutACommonNameTheUriSanIsThePrincipal) {
  std::string owner;
  const grpc::Status s = CreateAs("uri", &owner);
  ASSERT_TRUE(s.ok()) << s.error_message();
  EXPECT_EQ(owner, "spiffe://ships.test/carol");
}

TEST_F(MtlsIdentityTest, ThenTheDnsSan) {
  std::string owner;
  const grpc::Status s = CreateAs("dns", &owner);
  ASSERT_TRUE(s.ok()) << s.error_message();
  EXPECT_EQ(owner, "dave.ships.test");
}

TEST_F(MtlsIdentityTest, ACertificateWithoutAnyIdentityIsRefused) {
  std::string owner;
  const grpc::Status s = CreateAs("none", &owner);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::UNAUTHENTICATED) << s.error_message();
  EXPECT_EQ(server_->sessions().size(), 0u);
  // Nor may it see what the anonymous principal owns (e.g. sessions restored
  // from an unauthenticated server's state files).
  ASSERT_TRUE(server_->sessions().Create(StraightLineCreate(), /*owner=*/"").ok());
  auto stub = Stub("none");
  grpc::ClientContext ctx;
  v1::ListSessionsResponse list;
  EXPECT_EQ(stub->ListSessions(&ctx, {}, &list).error_code(), grpc::StatusCode::UNAUTHENTICATED);
  EXPECT_EQ(list.sessions_size(), 0);
}

}  // namespace
}  // namespace shipctl
