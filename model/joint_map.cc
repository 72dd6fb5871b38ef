#include "model/joint_map.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <utility>

#include "model/canonical_skeleton.h"

namespace mocap {

CanonicalJointSource CanonicalJointSource::AtJoint(int joint) {
  CanonicalJointSource s;
  s.terms.push_back({joint, Vec3::Zero(), 1.0});
  return s;
}

CanonicalJointSource CanonicalJointSource::AtRestPoint(const Skeleton& skeleton, int joint,
                                                       const Vec3& point_in_world) {
  CanonicalJointSource s;
  // Rest frames have world orientation: the local offset is the world difference.
  s.terms.push_back({joint, point_in_world - skeleton.RestPosition(joint), 1.0});
  return s;
}

CanonicalJointSource CanonicalJointSource::AtSite(const Skeleton& skeleton, int site) {
  CanonicalJointSource s;
  const Site& st = skeleton.sites()[site];
  s.terms.push_back({st.joint, st.offset, 1.0});
  return s;
}

CanonicalJointSource CanonicalJointSource::Blend(const CanonicalJointSource& a,
                                                 const CanonicalJointSource& b, double t) {
  CanonicalJointSource s;
  for (Term term : a.terms) {
    term.weight *= 1.0 - t;
    s.terms.push_back(term);
  }
  for (Term term : b.terms) {
    term.weight *= t;
    s.terms.push_back(term);
  }
  return s;
}

Status CanonicalJointMap::Validate(const Skeleton& skeleton) const {
  const std::vector<std::string>& canonical = CanonicalJointNames();
  if (names != canonical) {
    return InvalidArgument("canonical joint map: the names are not the canonical joint names");
  }
  if (sources.size() != names.size()) {
    return InvalidArgument("canonical joint map: " + std::to_string(sources.size()) +
                           " sources for " + std::to_string(names.size()) + " joints");
  }
  for (size_t i = 0; i < sources.size(); ++i) {
    const std::string where = "canonical joint map: '" + names[i] + "'";
    if (sources[i].terms.empty()) return InvalidArgument(where + ": no source");
    double sum = 0;
    for (const CanonicalJointSource::Term& t : sources[i].terms) {
      if (t.joint < 0 || t.joint >= skeleton.num_joints()) {
        return OutOfRange(where + ": joint " + std::to_string(t.joint) + " is not in the skeleton");
      }
      if (!t.offset.allFinite()) return InvalidArgument(where + ": offset is not finite");
      if (!(t.weight >= 0) || !std::isfinite(t.weight)) {
        return InvalidArgument(where + ": weight is negative or not finite");
      }
      sum += t.weight;
    }
    if (std::abs(sum - 1.0) > 1e-9) {
      return InvalidArgument(where + ": weights sum to " + std::to_string(sum) + ", expected 1");
    }
  }
  return Status::Ok();
}

Points3 CanonicalJointPositions(const CanonicalJointMap& map, const Skeleton& skeleton,
                                const KinematicState& state) {
  (void)skeleton;  // the state carries the joint frames; the skeleton fixes what they mean
  const int n = static_cast<int>(map.sources.size());
  Points3 p(n, 3);
  for (int i = 0; i < n; ++i) {
    const CanonicalJointSource& s = map.sources[i];
    Vec3 acc = Vec3::Zero();
    for (const CanonicalJointSource::Term& t : s.terms) {
      acc += t.weight * (state.world_from_joint[t.joint] * t.offset);
    }
    if (s.terms.empty()) acc.setConstant(std::numeric_limits<double>::quiet_NaN());
    p.row(i) = acc.transpose();
  }
  return p;
}

Eigen::Matrix3Xd CanonicalJointJacobian(const CanonicalJointMap& map, const Skeleton& skeleton,
                                        const KinematicState& state, int k) {
  Eigen::Matrix3Xd J = Eigen::Matrix3Xd::Zero(3, skeleton.num_dofs());
  for (const CanonicalJointSource::Term& t : map.sources[k].terms) {
    AccumulatePointJacobian(skeleton, state, t.joint, state.world_from_joint[t.joint] * t.offset,
                            t.weight, J);
  }
  return J;
}

CanonicalJointMap IdentityCanonicalMap(const Skeleton& skeleton) {
  CanonicalJointMap map;
  map.names = CanonicalJointNames();
  for (const std::string& name : map.names) {
    const int j = skeleton.Find(name);
    map.sources.push_back(j >= 0 ? CanonicalJointSource::AtJoint(j) : CanonicalJointSource());
  }
  return map;
}

Result<CanonicalJointMap> MakeHumanCanonicalMap(const Skeleton& sk) {
  auto bone = [&](const std::string& name) -> Result<CanonicalJointSource> {
    const int j = sk.Find(name);
    if (j < 0) {
      return NotFound("MakeHuman canonical map: the skeleton has no bone '" + name + "'");
    }
    return CanonicalJointSource::AtJoint(j);
  };
  // The MakeHuman bone at each canonical joint, or "" for joints built otherwise below.
  const std::vector<std::pair<std::string, std::string>> bones = {
      {"pelvis", "Hips"},
      {"spine", "Spine"},
      {"chest", "Spine1"},
      {"neck", "Neck"},
      {"head", ""},
      {"left_clavicle", "LeftShoulder"},
      {"left_shoulder", "LeftArm"},
      {"left_elbow", "LeftForeArm"},
      {"left_wrist", "LeftHand"},
      {"right_clavicle", "RightShoulder"},
      {"right_shoulder", "RightArm"},
      {"right_elbow", "RightForeArm"},
      {"right_wrist", "RightHand"},
      {"left_hip", "LeftUpLeg"},
      {"left_knee", "LeftLeg"},
      {"left_ankle", "LeftFoot"},
      {"left_toe", "LeftToeBase"},
      {"right_hip", "RightUpLeg"},
      {"right_knee", "RightLeg"},
      {"right_ankle", "RightFoot"},
      {"right_toe", "RightToeBase"},
  };
  CanonicalJointMap map;
  map.names = CanonicalJointNames();
  for (const std::string& name : map.names) {
    const auto it =
        std::find_if(bones.begin(), bones.end(), [&](const auto& b) { return b.first == name; });
    if (it == bones.end()) {
      return Internal("MakeHuman canonical map: no rule for canonical joint '" + name + "'");
    }
    if (name == "head") {
      const int site = sk.FindSite("Head_centre");
      if (site < 0) {
        return NotFound("MakeHuman canonical map: the skeleton has no site 'Head_centre'");
      }
      map.sources.push_back(CanonicalJointSource::AtSite(sk, site));
      continue;
    }
    MOCAP_ASSIGN_OR_RETURN(CanonicalJointSource s, bone(it->second));
    map.sources.push_back(std::move(s));
  }
  MOCAP_RETURN_IF_ERROR(map.Validate(sk));
  return map;
}

}  // namespace mocap
