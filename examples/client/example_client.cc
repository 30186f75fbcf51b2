// Creates a session on a ship_server, steps it ten times from a ship at rest
// 10 m off a straight path, prints each bounded control, closes the session.
// Usage: example_client HOST:PORT
#include <cstdio>
#include <memory>

#include "client/ship_control_client.h"

int main(int argc, char** argv) {
  if (argc != 2) return std::fprintf(stderr, "usage: %s HOST:PORT\n", argv[0]), 2;
  shipctl::ClientOptions options;
  options.target = argv[1];
  auto client = shipctl::ShipControlClient::Connect(options);
  if (!client.ok()) return std::fprintf(stderr, "%s\n", client.status().ToString().c_str()), 1;

  shipctl::v1::CreateSessionRequest create;  // default controller: LTV MPC, paper's ship
  shipctl::v1::LineSegment* line = create.mutable_path()->add_segments()->mutable_line();
  line->set_length_m(1000);
  line->set_speed_mps(4);
  create.mutable_initial_pose()->set_y_m(10);
  auto session = (*client)->CreateSession(create);
  if (!session.ok()) return std::fprintf(stderr, "%s\n", session.status().ToString().c_str()), 1;

  for (int k = 0; k < 10; ++k) {
    shipctl::v1::StepRequest step;
    step.set_session_id(session->session_id());
    step.set_seq(k + 1);
    step.set_t_s(0.5 * k);  // the default sample time
    step.mutable_pose()->set_y_m(10);
    auto reply = (*client)->Step(step);
    if (!reply.ok()) return std::fprintf(stderr, "%s\n", reply.status().ToString().c_str()), 1;
    std::printf("t=%.1f s  surge %.0f N  yaw %.0f N m\n", step.t_s(), reply->applied().surge_n(),
                reply->applied().yaw_nm());
  }
  return (*client)->CloseSession(session->session_id()).ok() ? 0 : 1;
}
