// Test support: a small JSON reader for the server's hand-written JSON (the
// live view's API). Objects keep their members in order in a vector, so no
// hash map is involved (google.protobuf.Struct's Map crashes in TSan builds
// against Debian's uninstrumented libprotobuf). Strings: \" \\ \/ \b \f \n \r
// \t and \u00XX (ASCII) escapes; anything else is passed through as bytes.
#ifndef SHIPCTL_TESTS_TESTING_JSON_H_
#define SHIPCTL_TESTS_TESTING_JSON_H_

#include <cstdlib>
#include <optional>
#include <string>
#include <utility>
#include <vector>

namespace shipctl::test_support {

struct Json {
  enum class Kind { kNull, kBool, kNumber, kString, kArray, kObject };
  Kind kind = Kind::kNull;
  bool boolean = false;
  double number = 0;
  std::string string;
  std::vector<Json> array;
  std::vector<std::pair<std::string, Json>> object;

  // The member `key` of an object, or a null value when absent.
  const Json& operator[](const std::string& key) const {
    static const Json kAbsent;
    for (const auto& [k, v] : object) {
      if (k == key) return v;
    }
    return kAbsent;
  }
  bool has(const std::string& key) const {
    for (const auto& member : object) {
      if (member.first == key) return true;
    }
    return false;
  }
  bool is_null() const { return kind == Kind::kNull; }

  // The value of `text`, or nullopt when it is not one JSON value.
  static std::optional<Json> Parse(const std::string& text) {
    size_t at = 0;
    std::optional<Json> value = ParseValue(text, &at);
    SkipSpace(text, &at);
    if (!value.has_value() || at != text.size()) return std::nullopt;
    return value;
  }

 private:
  static void SkipSpace(const std::string& s, size_t* at) {
    while (*at < s.size() &&
           (s[*at] == ' ' || s[*at] == '\n' || s[*at] == '\r' || s[*at] == '\t')) {
      ++*at;
    }
  }
  static bool Literal(const std::string& s, size_t* at, const char* word) {
    const std::string w(word);
    if (s.compare(*at, w.size(), w) != 0) return false;
    *at += w.size();
    return true;
  }
  static std::optional<std::string> ParseString(const std::string& s, size_t* at) {
    if (*at >= s.size() || s[*at] != '"') return std::nullopt;
    std::string out;
    for (++*at; *at < s.size(); ++*at) {
      const char c = s[*at];
      if (c == '"') {
        ++*at;
        return out;
      }
      if (c != '\\') {
        out += c;
        continue;
      }
      if (++*at >= s.size()) return std::nullopt;
      switch (s[*at]) {
        case '"':
          out += '"';
          break;
        case '\\':
          out += '\\';
          break;
        case '/':
          out += '/';
          break;
        case 'b':
          out += '\b';
          break;
        case 'f':
          out += '\f';
          break;
        case 'n':
          out += '\n';
          break;
        case 'r':
          out += '\r';
          break;
        case 't':
          out += '\t';
          break;
        case 'u': {
          if (*at + 4 >= s.size()) return std::nullopt;
          const long code = std::strtol(s.substr(*at + 1, 4).c_str(), nullptr, 16);
          if (code > 0x7f) return std::nullopt;
          out += static_cast<char>(code);
          *at += 4;
          break;
        }
        default:
          return std::nullopt;
      }
    }
    return std::nullopt;
  }
  static std::optional<Json> ParseValue(const std::string& s, size_t* at) {
    SkipSpace(s, at);
    if (*at >= s.size()) return std::nullopt;
    Json v;
    const char c = s[*at];
    if (c == '{') {
      v.kind = Kind::kObject;
      ++*at;
      SkipSpace(s, at);
      if (*at < s.size() && s[*at] == '}') return ++*at, v;
      while (true) {
        SkipSpace(s, at);
        std::optional<std::string> key = ParseString(s, at);
        SkipSpace(s, at);
        if (!key.has_value() || *at >= s.size() || s[*at] != ':') return std::nullopt;
        ++*at;
        std::optional<Json> member = ParseValue(s, at);
        if (!member.has_value()) return std::nullopt;
        v.object.emplace_back(*std::move(key), *std::move(member));
        SkipSpace(s, at);
        if (*at < s.size() && s[*at] == ',') {
          ++*at;
          continue;
        }
        if (*at < s.size() && s[*at] == '}') return ++*at, v;
        return std::nullopt;
      }
    }
    if (c == '[') {
      v.kind = Kind::kArray;
      ++*at;
      SkipSpace(s, at);
      if (*at < s.size() && s[*at] == ']') return ++*at, v;
      while (true) {
        std::optional<Json> element = ParseValue(s, at);
        if (!element.has_value()) return std::nullopt;
        v.array.push_back(*std::move(element));
        SkipSpace(s, at);
        if (*at < s.size() && s[*at] == ',') {
          ++*at;
          continue;
        }
        if (*at < s.size() && s[*at] == ']') return ++*at, v;
        return std::nullopt;
      }
    }
    if (c == '"') {
      std::optional<std::string> str = ParseString(s, at);
      if (!str.has_value()) return std::nullopt;
      v.kind = Kind::kString;
      v.string = *std::move(str);
      return v;
    }
    if (Literal(s, at, "true")) {
      v.kind = Kind::kBool;
      v.boolean = true;
      return v;
    }
    if (Literal(s, at, "false")) {
      v.kind = Kind::kBool;
      return v;
    }
    if (Literal(s, at, "null")) return v;
    const char* begin = s.c_str() + *at;
    char* end = nullptr;
    v.number = std::strtod(begin, &end);
    if (end == begin) return std::nullopt;
    v.kind = Kind::kNumber;
    *at += static_cast<size_t>(end - begin);
    return v;
  }
};

}  // namespace shipctl::test_support

#endif  // SHIPCTL_TESTS_TESTING_JSON_H_
