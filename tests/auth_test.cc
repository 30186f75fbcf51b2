// Units of server/service/auth: the tokens file, constant-time comparison and
// lookup, principal extraction, TLS credential files, and the Caller rules.
#include "server/service/auth.h"

#include <cstdio>
#include <fstream>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "gtest/gtest.h"

#include "server/service/session_manager.h"

namespace shipctl {
namespace {

constexpr char kAliceToken[] = "alice-token-0123456789";
constexpr char kBobToken[] = "bob-token-0123456789ab";
constexpr char kRootToken[] = "root-token-0123456789";

constexpr char kTable[] =
    "# shipctl tokens\n"
    "\n"
    "alice-token-0123456789 alice\n"
    "   bob-token-0123456789ab\tbob   \n"
    "root-token-0123456789 ops admin\n"
    "alice-token-second-9876 alice\n";

TokenTable MustParse(const std::string& text) {
  absl::StatusOr<TokenTable> table = TokenTable::Parse(text, "tokens.txt");
  EXPECT_TRUE(table.ok()) << table.status();
  return table.ok() ? *std::move(table) : TokenTable::Parse("x0123456789abcdef p", "").value();
}

// ------------------------------------------------------------ ConstantTimeEquals

TEST(ConstantTimeEqualsTest, IsStringEquality) {
  EXPECT_TRUE(ConstantTimeEquals("", ""));
  EXPECT_TRUE(ConstantTimeEquals("abc", "abc"));
  EXPECT_FALSE(ConstantTimeEquals("abc", "abd"));
  EXPECT_FALSE(ConstantTimeEquals("abd", "abc"));
  EXPECT_FALSE(ConstantTimeEquals("xbc", "abc"));
  EXPECT_FALSE(ConstantTimeEquals("ab", "abc"));  // prefix
  EXPECT_FALSE(ConstantTimeEquals("abc", "ab"));  // extension
  EXPECT_FALSE(ConstantTimeEquals("", "a"));
  EXPECT_FALSE(ConstantTimeEquals("a", ""));
  // A zero byte past the end must not make a shorter string equal.
  EXPECT_FALSE(ConstantTimeEquals(std::string("ab"), std::string("ab\0", 3)));
  EXPECT_FALSE(ConstantTimeEquals(std::string("ab\0", 3), std::string("ab")));
  EXPECT_TRUE(ConstantTimeEquals(std::string("a\0b", 3), std::string("a\0b", 3)));
  // High bytes.
  EXPECT_FALSE(ConstantTimeEquals("\x80", "\x00"));
  EXPECT_TRUE(ConstantTimeEquals("\xff\xfe", "\xff\xfe"));
}

// ------------------------------------------------------------ TokenTable

TEST(TokenTableTest, ParsesTokensPrincipalsAndAdmins) {
  TokenTable table = MustParse(kTable);
  EXPECT_EQ(table.size(), 4u);

  const Caller* alice = table.Lookup(kAliceToken);
  ASSERT_NE(alice, nullptr);
  EXPECT_EQ(alice->principal, "alice");
  EXPECT_FALSE(alice->admin);

  const Caller* bob = table.Lookup(kBobToken);  // leading blanks, tab, trailing blanks
  ASSERT_NE(bob, nullptr);
  EXPECT_EQ(bob->principal, "bob");
  EXPECT_FALSE(bob->admin);

  const Caller* root = table.Lookup(kRootToken);
  ASSERT_NE(root, nullptr);
  EXPECT_EQ(root->principal, "ops");
  EXPECT_TRUE(root->admin);

  // A second token of the same principal.
  const Caller* alice2 = table.Lookup("alice-token-second-9876");
  ASSERT_NE(alice2, nullptr);
  EXPECT_EQ(alice2->principal, "alice");
}

TEST(TokenTableTest, LookupMatchesOnlyTheWholeToken) {
  TokenTable table = MustParse(kTable);
  const std::string alice = kAliceToken;
  EXPECT_EQ(table.Lookup(""), nullptr);
  EXPECT_EQ(table.Lookup(alice.substr(0, alice.size() - 1)), nullptr);  // prefix
  EXPECT_EQ(table.Lookup(alice + "0"), nullptr);                        // extension
  EXPECT_EQ(table.Lookup("Alice-token-0123456789"), nullptr);           // case matters
  EXPECT_EQ(table.Lookup("alice"), nullptr);                            // a principal
  EXPECT_EQ(table.Lookup("alice-token-0123456789 alice"), nullptr);     // a whole line
  // Last entry, so that a lookup which stopped early would miss it.
  EXPECT_NE(table.Lookup("alice-token-second-9876"), nullptr);
}

// Each bad line names the file and the line; nothing is half-loaded.
TEST(TokenTableTest, BadLinesNameFileAndLine) {
  struct Case {
    std::string text;
    std::string where;  // "tokens.txt:N"
    std::string what;   // part of the message
  };
  const std::vector<Case> cases = {
      {"# ok\nalice-token-0123456789\n", "tokens.txt:2:", "TOKEN PRINCIPAL [admin]"},
      {"alice-token-0123456789 alice admin extra\n", "tokens.txt:1:", "TOKEN PRINCIPAL"},
      {"alice-token-0123456789 alice\nbob-token-0123456789ab bob root\n",
       "tokens.txt:2:", "'admin'"},
      {"short alice\n", "tokens.txt:1:", "shorter than 16"},
      {"\n\nalice-token-0123456789 alice\nalice-token-0123456789 mallory\n",
       "tokens.txt:4:", "duplicate token"},
      {"alice-token-01234\x01"
       "56789 alice\n",
       "tokens.txt:1:", "non-printable"},
      {"alice-token-0123456789 al\x7fice\n", "tokens.txt:1:", "principal"},
  };
  for (const Case& c : cases) {
    absl::StatusOr<TokenTable> table = TokenTable::Parse(c.text, "tokens.txt");
    ASSERT_FALSE(table.ok()) << c.text;
    EXPECT_EQ(table.status().code(), absl::StatusCode::kInvalidArgument);
    EXPECT_TRUE(absl::StartsWith(table.status().message(), c.where)) << table.status();
    EXPECT_TRUE(absl::StrContains(table.status().message(), c.what)) << table.status();
    EXPECT_FALSE(absl::StrContains(table.status().message(), "\n")) << table.status();
  }
}

TEST(TokenTableTest, ErrorsDoNotQuoteTheToken) {
  absl::StatusOr<TokenTable> table =
      TokenTable::Parse("alice-token-0123456789 alice\nalice-token-0123456789 bob\n", "t");
  ASSERT_FALSE(table.ok());
  EXPECT_FALSE(absl::StrContains(table.status().message(), "alice-token")) << table.status();
}

TEST(TokenTableTest, EmptyTableIsAnError) {
  for (const char* text : {"", "\n\n", "# only comments\n  # and more\n"}) {
    absl::StatusOr<TokenTable> table = TokenTable::Parse(text, "empty.txt");
    ASSERT_FALSE(table.ok()) << text;
    EXPECT_TRUE(absl::StrContains(table.status().message(), "empty.txt: no tokens"))
        << table.status();
  }
}

TEST(TokenTableTest, LoadReadsAFileAndReportsAMissingOne) {
  const std::string path = ::testing::TempDir() + "/auth_test_tokens.txt";
  {
    std::ofstream out(path);
    out << kTable;
  }
  absl::StatusOr<TokenTable> table = TokenTable::Load(path);
  ASSERT_TRUE(table.ok()) << table.status();
  EXPECT_EQ(table->size(), 4u);
  {
    std::ofstream out(path);
    out << "alice-token-0123456789 alice\nbad\n";
  }
  table = TokenTable::Load(path);
  ASSERT_FALSE(table.ok());
  EXPECT_TRUE(absl::StartsWith(table.status().message(), path + ":2:")) << table.status();
  std::remove(path.c_str());
  EXPECT_EQ(TokenTable::Load(path).status().code(), absl::StatusCode::kNotFound);
}

// ------------------------------------------------------------ Authenticator

std::shared_ptr<const TokenTable> SharedTable() {
  return std::make_shared<const TokenTable>(MustParse(kTable));
}

TEST(AuthenticatorTest, WithoutTokensEveryoneIsAnonymous) {
  Authenticator auth({});
  EXPECT_FALSE(auth.requires_token());
  for (const std::vector<absl::string_view>& headers :
       {std::vector<absl::string_view>{}, std::vector<absl::string_view>{"Bearer whatever"}}) {
    absl::StatusOr<Caller> caller = auth.Authenticate(headers, "alice");
    ASSERT_TRUE(caller.ok()) << caller.status();
    EXPECT_EQ(caller->principal, "");  // the CN is not used unless asked for
    EXPECT_FALSE(caller->admin);
  }
}

TEST(AuthenticatorTest, ClientCertificateNameIsThePrincipalWithoutTokens) {
  AuthenticatorOptions options;
  options.client_cert_principal = true;
  Authenticator auth(options);
  absl::StatusOr<Caller> caller = auth.Authenticate({}, "alice");
  ASSERT_TRUE(caller.ok()) << caller.status();
  EXPECT_EQ(caller->principal, "alice");
  EXPECT_FALSE(caller->admin);
  // No identity in the certificate: refused, never the anonymous "".
  caller = auth.Authenticate({}, "");
  EXPECT_EQ(caller.status().code(), absl::StatusCode::kUnauthenticated) << caller.status();
}

TEST(AuthenticatorTest, ValidBearerTokenGivesItsPrincipal) {
  AuthenticatorOptions options;
  options.tokens = SharedTable();
  options.client_cert_principal = true;  // tokens take precedence
  Authenticator auth(options);
  EXPECT_TRUE(auth.requires_token());
  const std::string alice = kAliceToken;
  for (const std::string& header :
       {"Bearer " + alice, "bearer " + alice, "BEARER  " + alice, " Bearer " + alice + " "}) {
    absl::StatusOr<Caller> caller = auth.Authenticate({header}, "bob");
    ASSERT_TRUE(caller.ok()) << header << ": " << caller.status();
    EXPECT_EQ(caller->principal, "alice");
    EXPECT_FALSE(caller->admin);
  }
  absl::StatusOr<Caller> root = auth.Authenticate({absl::StrCat("Bearer ", kRootToken)}, "");
  ASSERT_TRUE(root.ok()) << root.status();
  EXPECT_EQ(root->principal, "ops");
  EXPECT_TRUE(root->admin);
}

TEST(AuthenticatorTest, MissingWrongOrMalformedTokenIsUnauthenticated) {
  AuthenticatorOptions options;
  options.tokens = SharedTable();
  Authenticator auth(options);
  const std::string alice = kAliceToken;
  const std::vector<std::vector<std::string>> bad = {
      {},                                               // none
      {"Bearer wrong-token-0123456789"},                // unknown
      {"Bearer "},                                      // empty
      {"Bearer"},                                       // no token
      {alice},                                          // no scheme
      {"Basic " + alice},                               // other scheme
      {"Bearer " + alice.substr(0, alice.size() - 1)},  // prefix
  };
  for (const std::vector<std::string>& strings : bad) {
    const std::vector<absl::string_view> headers(strings.begin(), strings.end());
    absl::StatusOr<Caller> caller = auth.Authenticate(headers, "alice");
    ASSERT_FALSE(caller.ok()) << (headers.empty() ? "(none)" : headers[0]);
    EXPECT_EQ(caller.status().code(), absl::StatusCode::kUnauthenticated) << caller.status();
    EXPECT_FALSE(absl::StrContains(caller.status().message(), "token-0123")) << caller.status();
  }
  // Two headers, even if one is valid: ambiguous.
  const std::string good = "Bearer " + alice;
  absl::StatusOr<Caller> caller = auth.Authenticate({good, "Bearer other-token-0123456789"}, "");
  EXPECT_EQ(caller.status().code(), absl::StatusCode::kUnauthenticated);
}

// ------------------------------------------------------------ Caller rules

TEST(CallerTest, OwnerManagesAndSteersAdminOnlyManages) {
  const Caller alice{"alice", false};
  const Caller ops{"ops", true};
  const Caller anonymous{};
  EXPECT_TRUE(alice.CanManage("alice"));
  EXPECT_TRUE(alice.CanSteer("alice"));
  EXPECT_FALSE(alice.CanManage("bob"));
  EXPECT_FALSE(alice.CanSteer("bob"));
  EXPECT_FALSE(alice.CanManage(""));
  EXPECT_TRUE(ops.CanManage("alice"));
  EXPECT_FALSE(ops.CanSteer("alice"));
  EXPECT_TRUE(anonymous.CanManage(""));
  EXPECT_TRUE(anonymous.CanSteer(""));
  EXPECT_FALSE(anonymous.CanManage("alice"));
}

// ------------------------------------------------------------ TLS files

TEST(ServerTlsCredentialsTest, ReportsMissingAndNonPemFiles) {
  const std::string dir = ::testing::TempDir();
  const std::string not_pem = dir + "/auth_test_not.pem";
  {
    std::ofstream out(not_pem);
    out << "not a certificate\n";
  }
  const std::string missing = dir + "/auth_test_missing.pem";
  EXPECT_EQ(MakeServerTlsCredentials(missing, missing, "").status().code(),
            absl::StatusCode::kNotFound);
  absl::StatusOr<std::shared_ptr<grpc::ServerCredentials>> creds =
      MakeServerTlsCredentials(not_pem, not_pem, "");
  EXPECT_EQ(creds.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_TRUE(absl::StrContains(creds.status().message(), "no PEM block")) << creds.status();
  EXPECT_EQ(MakeServerTlsCredentials("", not_pem, "").status().code(),
            absl::StatusCode::kInvalidArgument);
  std::remove(not_pem.c_str());
}

}  // namespace
}  // namespace shipctl
