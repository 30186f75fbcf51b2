// Test support: a plain HTTP/1.0 GET (or another method) against a
// "HOST:PORT" address over IPv4, for the server's metrics listener.
#ifndef SHIPCTL_TESTS_TESTING_HTTP_GET_H_
#define SHIPCTL_TESTS_TESTING_HTTP_GET_H_

#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include "absl/strings/ascii.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"

namespace shipctl::test_support {

struct HttpResult {
  int status = 0;       // 0: no (parsable) answer
  std::string raw;      // the whole response, status line and headers included
  std::string headers;  // the header block, without the status line
  std::string body;
};

// `request_headers`: more header lines, e.g. {"Authorization", "Bearer ..."}.
inline HttpResult HttpRequestTo(
    const std::string& address, const std::string& method, const std::string& target,
    const std::vector<std::pair<std::string, std::string>>& request_headers = {}) {
  HttpResult result;
  const size_t colon = address.rfind(':');
  int port = 0;
  if (colon == std::string::npos || !absl::SimpleAtoi(address.substr(colon + 1), &port)) {
    return result;
  }
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_port = htons(static_cast<uint16_t>(port));
  inet_pton(AF_INET, address.substr(0, colon).c_str(), &addr.sin_addr);
  if (connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) == 0) {
    std::string req = absl::StrCat(method, " ", target, " HTTP/1.0\r\n");
    bool host_given = false;
    for (const auto& [name, value] : request_headers) {
      absl::StrAppend(&req, name, ": ", value, "\r\n");
      host_given = host_given || absl::AsciiStrToLower(name) == "host";
    }
    if (!host_given) absl::StrAppend(&req, "Host: ", address, "\r\n");
    req += "\r\n";
    if (write(fd, req.data(), req.size()) == static_cast<ssize_t>(req.size())) {
      char buf[4096];
      for (ssize_t n; (n = read(fd, buf, sizeof(buf))) > 0;) result.raw.append(buf, n);
    }
  }
  close(fd);
  const size_t head_end = result.raw.find("\r\n\r\n");
  const size_t line_end = result.raw.find("\r\n");
  if (head_end == std::string::npos) return result;
  std::vector<std::string> status_line = absl::StrSplit(result.raw.substr(0, line_end), ' ');
  if (status_line.size() < 2 || !absl::SimpleAtoi(status_line[1], &result.status)) {
    result.status = 0;
  }
  result.headers = result.raw.substr(line_end + 2, head_end - line_end - 2);
  result.body = result.raw.substr(head_end + 4);
  return result;
}

inline HttpResult HttpGet(const std::string& address, const std::string& target,
                          const std::vector<std::pair<std::string, std::string>>& headers = {}) {
  return HttpRequestTo(address, "GET", target, headers);
}

}  // namespace shipctl::test_support

#endif  // SHIPCTL_TESTS_TESTING_HTTP_GET_H_
