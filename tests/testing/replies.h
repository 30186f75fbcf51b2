// Test support: comparing step replies of two runs of one controller.
#ifndef SHIPCTL_TESTS_TESTING_REPLIES_H_
#define SHIPCTL_TESTS_TESTING_REPLIES_H_

#include <string>

#include "gtest/gtest.h"
#include <google/protobuf/util/message_differencer.h>

#include "shipctl/v1/control_service.pb.h"

namespace shipctl::test_support {

// Equal but for the server's own timing (compute_time_us) and the session's
// id (a reference run has another); the difference when not.
inline ::testing::AssertionResult SameReplyButIdAndTiming(v1::StepReply a, v1::StepReply b) {
  for (v1::StepReply* r : {&a, &b}) {
    r->clear_compute_time_us();
    r->clear_session_id();
  }
  std::string diff;
  google::protobuf::util::MessageDifferencer differencer;
  differencer.ReportDifferencesToString(&diff);
  if (differencer.Compare(a, b)) return ::testing::AssertionSuccess();
  return ::testing::AssertionFailure() << diff;
}

}  // namespace shipctl::test_support

#endif  // SHIPCTL_TESTS_TESTING_REPLIES_H_
