#include "tests/testing/requests.h"

namespace shipctl::test_support {

v1::CreateSessionRequest StraightLineCreate(const std::string& label, double length_m,
                                            double speed_mps) {
  v1::CreateSessionRequest req;
  req.mutable_config();
  v1::LineSegment* line = req.mutable_path()->add_segments()->mutable_line();
  line->set_length_m(length_m);
  line->set_speed_mps(speed_mps);
  req.mutable_initial_pose();
  req.set_label(label);
  return req;
}

v1::ShipParameters PapersShip() {
  v1::ShipParameters s;
  s.set_m11_kg(120e3);
  s.set_m22_kg(177.9e3);
  s.set_m33_kgm2(636e5);
  s.set_d11_kgps(215e2);
  s.set_d22_kgps(177e3);
  s.set_d33_kgm2ps(802e4);
  return s;
}

v1::StepRequest StepOnLine(const std::string& id, uint64_t k, const LineStep& at) {
  v1::StepRequest req;
  req.set_session_id(id);
  req.set_seq(k);
  const double t = at.sample_time_s * static_cast<double>(k);
  req.set_t_s(t);
  req.mutable_pose()->set_x_m(at.speed_mps * t + at.x_offset_m);
  req.mutable_pose()->set_y_m(at.y_m);
  req.mutable_pose()->set_psi_rad(at.psi_rad);
  req.set_want_prediction(at.want_prediction);
  return req;
}

}  // namespace shipctl::test_support
