#include "recon/synth/procedural_motion.h"

#include <algorithm>
#include <cmath>

#include "model/canonical_skeleton.h"
#include "model/kinematics.h"

namespace mocap {

Status ProceduralMotionOptions::Validate() const {
  if (num_frames < 1) return InvalidArgument("procedural motion: num_frames must be >= 1");
  if (!(fps > 0)) return InvalidArgument("procedural motion: fps must be > 0");
  if (!(circle_radius >= 0))
    return InvalidArgument("procedural motion: circle_radius must be >= 0");
  if (!(walk_speed >= 0)) return InvalidArgument("procedural motion: walk_speed must be >= 0");
  if (!(gait_period > 0) || !(gesture_period > 0)) {
    return InvalidArgument("procedural motion: periods must be > 0");
  }
  if (!(gesture_amplitude >= 0 && gesture_amplitude <= 1)) {
    return InvalidArgument("procedural motion: gesture_amplitude must be in [0, 1]");
  }
  return Status::Ok();
}

Result<std::vector<Eigen::VectorXd>> MakeProceduralMotion(const Skeleton& sk,
                                                          const ProceduralMotionOptions& o) {
  MOCAP_RETURN_IF_ERROR(o.Validate());
  for (const std::string& name : CanonicalJointNames()) {
    if (sk.Find(name) < 0) {
      return InvalidArgument("procedural motion: the skeleton has no joint '" + name +
                             "' (it needs the canonical skeleton)");
    }
  }
  auto dof = [&](const std::string& joint, const std::string& dof_name) {
    const int j = sk.Find(joint);
    const Joint& jt = sk.joint(j);
    const int base = sk.dof_offset(j) + (jt.type == JointType::kFree ? 3 : 0);
    for (size_t k = 0; k < jt.dof_names.size(); ++k) {
      if (jt.dof_names[k] == dof_name) return base + static_cast<int>(k);
    }
    return -1;
  };
  const int i_yaw = dof("pelvis", "yaw");
  const Vec3 pelvis_rest = sk.RestPosition(0);
  std::vector<int> sole_sites;
  for (const char* s : {"left_heel", "left_toe_tip", "right_heel", "right_toe_tip"}) {
    sole_sites.push_back(sk.FindSite(s));
  }
  double rest_sole = 1e9;
  for (int s : sole_sites) rest_sole = std::min(rest_sole, sk.SiteRestPosition(s).z());

  std::vector<Eigen::VectorXd> poses;
  poses.reserve(o.num_frames);
  for (int f = 0; f < o.num_frames; ++f) {
    const double t = f / o.fps;
    Eigen::VectorXd q = Eigen::VectorXd::Zero(sk.num_dofs());
    // Walk counter-clockwise round a circle centred at the origin, facing along its tangent.
    // Yaw y turns the rest facing -Y into (sin y, -cos y); the tangent at angle a is
    // (-sin a, cos a), so y = a + pi.
    const double a = o.circle_radius > 0 ? o.walk_speed * t / o.circle_radius : 0.0;
    const double yaw = a + kPi;
    // The root's translation moves the pelvis from its rest place (behind the hip joints).
    q[0] = o.circle_radius * std::cos(a) - pelvis_rest.x();
    q[1] = o.circle_radius * std::sin(a) - pelvis_rest.y();
    q[i_yaw] = yaw;
    const double phi = 2 * kPi * t / o.gait_period;
    for (int side = 0; side < 2; ++side) {
      const std::string p = side == 0 ? "left_" : "right_";
      const double ph = phi + side * kPi;
      const double s = std::sin(ph);
      q[dof(p + "hip", "flexion")] = Deg(7.5 + 17.5 * s);
      // The knee flexes most in swing, as the hip swings forward.
      q[dof(p + "knee", "flexion")] = Deg(5 + 55 * std::pow(std::max(0.0, std::sin(ph + 0.9)), 2));
      q[dof(p + "ankle", "dorsiflexion")] = Deg(5 * std::sin(ph - 0.5));
      q[dof(p + "toe", "extension")] = Deg(10 * std::max(0.0, -std::sin(ph + 0.4)));
      q[dof(p + "hip", "abduction")] = Deg(-2);
      // Arms swing against the legs; gestures raise them periodically.
      const double gesture =
          o.gesture_amplitude * 0.5 *
          (1 - std::cos(2 * kPi * t / o.gesture_period + (side == 0 ? 0.0 : 0.8)));
      q[dof(p + "shoulder", "abduction")] = Deg(-20 + 80 * gesture);
      q[dof(p + "shoulder", "flexion")] = Deg(-18 * s);
      q[dof(p + "shoulder", "twist")] = Deg(10 * std::sin(phi * 0.5 + side));
      q[dof(p + "elbow", "flexion")] = Deg(20 + 12 * (1 - s) + 50 * gesture);
      q[dof(p + "wrist", "flexion")] = Deg(10 * std::sin(phi + side));
      q[dof(p + "clavicle", "elevation")] = Deg(8 * gesture);
    }
    q[dof("spine", "twist")] = Deg(-4 * std::sin(phi));
    q[dof("chest", "twist")] = Deg(-5 * std::sin(phi));
    q[dof("spine", "flexion")] = Deg(4);
    q[dof("neck", "twist")] = Deg(15 * std::sin(2 * kPi * t / 2.7));
    q[dof("head", "flexion")] = Deg(8 * std::sin(2 * kPi * t / 3.3));
    q[dof("pelvis", "roll")] = Deg(2 * std::sin(phi));
    // Put the lower foot on the floor.
    const KinematicState st = ForwardKinematics(sk, q);
    double low = 1e9;
    for (int s : sole_sites) low = std::min(low, SitePosition(sk, st, s).z());
    q[2] += rest_sole - low;
    poses.push_back(q);
  }
  return poses;
}

}  // namespace mocap
