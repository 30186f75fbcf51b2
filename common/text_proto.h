// Protobuf text format in and out, with the parser's first error as
// "LINE:COLUMN: message" (1-based).
#ifndef SHIPCTL_COMMON_TEXT_PROTO_H_
#define SHIPCTL_COMMON_TEXT_PROTO_H_

#include <string>

#include "absl/status/status.h"
#include "absl/strings/string_view.h"
#include "google/protobuf/message.h"

namespace shipctl {

// Parses `text` into `message` (cleared first). On failure InvalidArgument
// with the first error, "LINE:COLUMN: message", and `message` is unspecified.
absl::Status ParseTextProto(absl::string_view text, google::protobuf::Message* message);

// Reads PATH and parses it. NotFound ("cannot read 'PATH'") when unreadable;
// InvalidArgument "'PATH' is not a TYPE textproto: LINE:COLUMN: message" when
// it does not parse.
absl::Status ReadTextProtoFile(const std::string& path, google::protobuf::Message* message);

// The message in text format.
std::string ToTextProto(const google::protobuf::Message& message);

}  // namespace shipctl

#endif  // SHIPCTL_COMMON_TEXT_PROTO_H_
