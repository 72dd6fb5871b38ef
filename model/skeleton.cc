#include "model/skeleton.h"

#include <cmath>
#include <limits>
#include <set>

namespace mocap {

int DofCount(JointType type) {
  switch (type) {
    case JointType::kFree:
      return 6;
    case JointType::kBall:
      return 3;
    case JointType::kUniversal:
      return 2;
    case JointType::kHinge:
      return 1;
  }
  return 0;
}

int RotationCount(JointType type) { return type == JointType::kFree ? 3 : DofCount(type); }

const char* JointTypeName(JointType type) {
  switch (type) {
    case JointType::kFree:
      return "free";
    case JointType::kBall:
      return "ball";
    case JointType::kUniversal:
      return "universal";
    case JointType::kHinge:
      return "hinge";
  }
  return "?";
}

int Skeleton::AddJoint(Joint joint) {
  const int n = RotationCount(joint.type);
  if (joint.lower.empty()) joint.lower.assign(n, -std::numeric_limits<double>::infinity());
  if (joint.upper.empty()) joint.upper.assign(n, std::numeric_limits<double>::infinity());
  if (joint.dof_names.empty()) {
    for (int k = 0; k < n; ++k) joint.dof_names.push_back("r" + std::to_string(k));
  }
  dof_offsets_.push_back(num_dofs_);
  num_dofs_ += DofCount(joint.type);
  joints_.push_back(std::move(joint));
  return num_joints() - 1;
}

int Skeleton::AddSite(Site site) {
  sites_.push_back(std::move(site));
  return static_cast<int>(sites_.size()) - 1;
}

int Skeleton::Find(const std::string& name) const {
  for (int i = 0; i < num_joints(); ++i) {
    if (joints_[i].name == name) return i;
  }
  return -1;
}

int Skeleton::FindSite(const std::string& name) const {
  for (size_t i = 0; i < sites_.size(); ++i) {
    if (sites_[i].name == name) return static_cast<int>(i);
  }
  return -1;
}

std::vector<int> Skeleton::Children(int i) const {
  std::vector<int> c;
  for (int j = 0; j < num_joints(); ++j) {
    if (joints_[j].parent == i) c.push_back(j);
  }
  return c;
}

bool Skeleton::IsAncestorOrSelf(int ancestor, int joint) const {
  for (int j = joint; j >= 0; j = joints_[j].parent) {
    if (j == ancestor) return true;
  }
  return false;
}

Vec3 Skeleton::RestPosition(int i) const {
  Vec3 p = Vec3::Zero();
  for (int j = i; j >= 0; j = joints_[j].parent) p += joints_[j].offset;
  return p;
}

Vec3 Skeleton::SiteRestPosition(int site) const {
  return RestPosition(sites_[site].joint) + sites_[site].offset;
}

Points3 Skeleton::RestPositions() const {
  Points3 p(num_joints(), 3);
  for (int i = 0; i < num_joints(); ++i) {
    const int parent = joints_[i].parent;
    p.row(i) =
        (parent < 0 ? Vec3(joints_[i].offset) : Vec3(p.row(parent).transpose() + joints_[i].offset))
            .transpose();
  }
  return p;
}

std::vector<std::string> Skeleton::DofNames() const {
  std::vector<std::string> names;
  names.reserve(num_dofs_);
  for (const Joint& j : joints_) {
    if (j.type == JointType::kFree) {
      for (const char* t : {"tx", "ty", "tz"}) names.push_back(j.name + "." + t);
    }
    for (const std::string& d : j.dof_names) names.push_back(j.name + "." + d);
  }
  return names;
}

Eigen::VectorXd Skeleton::LowerBounds() const {
  Eigen::VectorXd b(num_dofs_);
  for (int i = 0; i < num_joints(); ++i) {
    int o = dof_offsets_[i];
    if (joints_[i].type == JointType::kFree) {
      b.segment<3>(o).setConstant(-std::numeric_limits<double>::infinity());
      o += 3;
    }
    for (size_t k = 0; k < joints_[i].lower.size(); ++k)
      b[o + static_cast<int>(k)] = joints_[i].lower[k];
  }
  return b;
}

Eigen::VectorXd Skeleton::UpperBounds() const {
  Eigen::VectorXd b(num_dofs_);
  for (int i = 0; i < num_joints(); ++i) {
    int o = dof_offsets_[i];
    if (joints_[i].type == JointType::kFree) {
      b.segment<3>(o).setConstant(std::numeric_limits<double>::infinity());
      o += 3;
    }
    for (size_t k = 0; k < joints_[i].upper.size(); ++k)
      b[o + static_cast<int>(k)] = joints_[i].upper[k];
  }
  return b;
}

Eigen::VectorXd Skeleton::Clamp(const Eigen::VectorXd& q) const {
  return q.cwiseMax(LowerBounds()).cwiseMin(UpperBounds());
}

Status Skeleton::Validate() const {
  if (joints_.empty()) return InvalidArgument("skeleton: no joints");
  std::set<std::string> names;
  for (int i = 0; i < num_joints(); ++i) {
    const Joint& j = joints_[i];
    const std::string where = "skeleton: joint " + std::to_string(i) + " '" + j.name + "'";
    if (j.name.empty()) return InvalidArgument(where + ": empty name");
    if (!names.insert(j.name).second) return InvalidArgument(where + ": duplicate name");
    if (i == 0 && j.parent != -1)
      return InvalidArgument(where + ": the first joint must be the root");
    if (i > 0 && (j.parent < 0 || j.parent >= i)) {
      return InvalidArgument(where + ": parent " + std::to_string(j.parent) +
                             " must be an earlier joint");
    }
    if (i > 0 && j.type == JointType::kFree) {
      return InvalidArgument(where + ": only the root may be a free joint");
    }
    if (!j.offset.allFinite()) return InvalidArgument(where + ": offset is not finite");
    const size_t n = RotationCount(j.type);
    if (j.axes.size() != n || j.lower.size() != n || j.upper.size() != n ||
        j.dof_names.size() != n) {
      return InvalidArgument(where + ": a " + JointTypeName(j.type) + " joint needs " +
                             std::to_string(n) + " axes, limits and dof names");
    }
    for (size_t k = 0; k < n; ++k) {
      if (!j.axes[k].allFinite() || std::abs(j.axes[k].norm() - 1.0) > 1e-9) {
        return InvalidArgument(where + ": axis " + std::to_string(k) + " is not a unit vector");
      }
      if (!(j.lower[k] <= j.upper[k])) {
        return InvalidArgument(where + ": limit " + std::to_string(k) + " has lower > upper");
      }
    }
  }
  for (const Site& s : sites_) {
    if (s.joint < 0 || s.joint >= num_joints()) {
      return InvalidArgument("skeleton: site '" + s.name + "' names no joint");
    }
  }
  return Status::Ok();
}

}  // namespace mocap
