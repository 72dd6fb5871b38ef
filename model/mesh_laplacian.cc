#include "model/mesh_laplacian.h"

#include <cmath>
#include <numeric>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/SparseCholesky>

namespace mocap {

namespace {

// Symmetric edge weights W (zero diagonal) of the mesh for `kind`.
Eigen::SparseMatrix<double> EdgeWeights(const TriMesh& mesh, LaplacianKind kind) {
  const int nv = mesh.num_vertices();
  std::vector<Eigen::Triplet<double>> t;
  t.reserve(6 * static_cast<size_t>(mesh.num_faces()));
  for (int f = 0; f < mesh.num_faces(); ++f) {
    for (int k = 0; k < 3; ++k) {
      // Corner a is opposite edge (b, c).
      const int a = mesh.F(f, k), b = mesh.F(f, (k + 1) % 3), c = mesh.F(f, (k + 2) % 3);
      double w = 1.0;
      if (kind != LaplacianKind::kUniform) {
        const Vec3 pa = mesh.V.row(a), pb = mesh.V.row(b), pc = mesh.V.row(c);
        const Vec3 u = pb - pa, v = pc - pa;
        const double twice_area = u.cross(v).norm();
        // A degenerate face has no angles to speak of: it adds nothing.
        w = twice_area > 1e-300 ? 0.5 * u.dot(v) / twice_area : 0.0;
      }
      t.emplace_back(b, c, w);
      t.emplace_back(c, b, w);
    }
  }
  Eigen::SparseMatrix<double> W(nv, nv);
  W.setFromTriplets(t.begin(), t.end());
  for (int col = 0; col < W.outerSize(); ++col) {
    for (Eigen::SparseMatrix<double>::InnerIterator it(W, col); it; ++it) {
      // Uniform: an edge counts once however many faces use it.
      if (kind == LaplacianKind::kUniform) it.valueRef() = 1.0;
      if (kind == LaplacianKind::kClampedCotangent && it.value() < 0) it.valueRef() = 0.0;
    }
  }
  return W;
}

Eigen::SparseMatrix<double> LaplacianFromWeights(const Eigen::SparseMatrix<double>& W,
                                                 bool normalise) {
  const int nv = static_cast<int>(W.rows());
  const Eigen::VectorXd degree = W * Eigen::VectorXd::Ones(nv);
  std::vector<Eigen::Triplet<double>> t;
  t.reserve(W.nonZeros() + nv);
  for (int col = 0; col < W.outerSize(); ++col) {
    for (Eigen::SparseMatrix<double>::InnerIterator it(W, col); it; ++it) {
      const int i = static_cast<int>(it.row());
      if (it.value() == 0.0) continue;
      if (!normalise) {
        t.emplace_back(i, col, -it.value());
      } else if (degree[i] > 0) {
        t.emplace_back(i, col, -it.value() / degree[i]);
      }
    }
  }
  for (int i = 0; i < nv; ++i) {
    if (!normalise) {
      if (degree[i] != 0.0) t.emplace_back(i, i, degree[i]);
    } else if (degree[i] > 0) {
      t.emplace_back(i, i, 1.0);
    }
  }
  Eigen::SparseMatrix<double> L(nv, nv);
  L.setFromTriplets(t.begin(), t.end());
  return L;
}

// Connected components of the vertices through the faces' edges; -1 for unused vertices.
std::vector<int> VertexComponents(const TriMesh& mesh, int* count) {
  const int nv = mesh.num_vertices();
  std::vector<int> parent(nv);
  std::iota(parent.begin(), parent.end(), 0);
  auto find = [&](int x) {
    while (parent[x] != x) x = parent[x] = parent[parent[x]];
    return x;
  };
  std::vector<bool> used(nv, false);
  for (int f = 0; f < mesh.num_faces(); ++f) {
    for (int k = 0; k < 3; ++k) {
      used[mesh.F(f, k)] = true;
      const int a = find(mesh.F(f, k)), b = find(mesh.F(f, (k + 1) % 3));
      if (a != b) parent[a] = b;
    }
  }
  std::vector<int> label(nv, -1), root_label(nv, -1);
  *count = 0;
  for (int v = 0; v < nv; ++v) {
    if (!used[v]) continue;
    const int r = find(v);
    if (root_label[r] < 0) root_label[r] = (*count)++;
    label[v] = root_label[r];
  }
  return label;
}

}  // namespace

const char* LaplacianKindName(LaplacianKind kind) {
  switch (kind) {
    case LaplacianKind::kUniform:
      return "uniform";
    case LaplacianKind::kCotangent:
      return "cotangent";
    case LaplacianKind::kClampedCotangent:
      return "clamped_cotangent";
  }
  return "unknown";
}

Eigen::SparseMatrix<double> MeshLaplacian(const TriMesh& mesh, LaplacianKind kind) {
  return LaplacianFromWeights(EdgeWeights(mesh, kind), /*normalise=*/false);
}

Eigen::SparseMatrix<double> NormalizedMeshLaplacian(const TriMesh& mesh, LaplacianKind kind) {
  return LaplacianFromWeights(EdgeWeights(mesh, kind), /*normalise=*/true);
}

struct DisplacementFieldSolver::Impl {
  Eigen::VectorXd weights;
  Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> solver;
};

DisplacementFieldSolver::DisplacementFieldSolver(std::unique_ptr<Impl> impl)
    : impl_(std::move(impl)) {}
DisplacementFieldSolver::DisplacementFieldSolver(DisplacementFieldSolver&&) noexcept = default;
DisplacementFieldSolver& DisplacementFieldSolver::operator=(DisplacementFieldSolver&&) noexcept =
    default;
DisplacementFieldSolver::~DisplacementFieldSolver() = default;

Result<DisplacementFieldSolver> DisplacementFieldSolver::Create(
    const TriMesh& mesh, const Eigen::VectorXd& target_weights, double smoothness,
    LaplacianKind kind) {
  const int nv = mesh.num_vertices();
  if (nv == 0) return InvalidArgument("displacement field: the mesh has no vertices");
  for (int f = 0; f < mesh.num_faces(); ++f) {
    for (int k = 0; k < 3; ++k) {
      if (mesh.F(f, k) < 0 || mesh.F(f, k) >= nv) {
        return InvalidArgument("displacement field: face " + std::to_string(f) +
                               " indexes a vertex out of range");
      }
    }
  }
  if (target_weights.size() != nv) {
    return InvalidArgument("displacement field: " + std::to_string(target_weights.size()) +
                           " target weights for " + std::to_string(nv) + " vertices");
  }
  for (int v = 0; v < nv; ++v) {
    if (!std::isfinite(target_weights[v]) || target_weights[v] < 0) {
      return InvalidArgument("displacement field: target weight of vertex " + std::to_string(v) +
                             " is negative or not finite");
    }
  }
  if (!std::isfinite(smoothness) || smoothness < 0) {
    return InvalidArgument("displacement field: smoothness " + FormatNumber(smoothness) +
                           " is negative or not finite");
  }
  if (smoothness == 0) {
    for (int v = 0; v < nv; ++v) {
      if (target_weights[v] == 0) {
        return InvalidArgument("displacement field: smoothness 0 leaves vertex " +
                               std::to_string(v) + " (target weight 0) undetermined");
      }
    }
  }
  int num_components = 0;
  const std::vector<int> component = VertexComponents(mesh, &num_components);
  std::vector<double> component_weight(num_components, 0.0);
  for (int v = 0; v < nv; ++v) {
    if (component[v] >= 0) component_weight[component[v]] += target_weights[v];
  }
  for (int c = 0; c < num_components; ++c) {
    if (!(component_weight[c] > 0)) {
      for (int v = 0; v < nv; ++v) {
        if (component[v] == c) {
          return InvalidArgument("displacement field: the connected component of vertex " +
                                 std::to_string(v) + " has no target of positive weight");
        }
      }
    }
  }

  auto impl = std::make_unique<Impl>();
  impl->weights = target_weights;
  const Eigen::SparseMatrix<double> n = NormalizedMeshLaplacian(mesh, kind);
  Eigen::SparseMatrix<double> a = smoothness * Eigen::SparseMatrix<double>(n.transpose() * n);
  Eigen::VectorXd diag = target_weights;
  // A vertex that no face uses and has no target is decoupled from everything: its field is 0.
  for (int v = 0; v < nv; ++v) {
    if (component[v] < 0 && diag[v] == 0) diag[v] = 1.0;
  }
  Eigen::SparseMatrix<double> w(nv, nv);
  std::vector<Eigen::Triplet<double>> t;
  for (int v = 0; v < nv; ++v) t.emplace_back(v, v, diag[v]);
  w.setFromTriplets(t.begin(), t.end());
  a += w;
  impl->solver.compute(a);
  if (impl->solver.info() != Eigen::Success) {
    return FailedPrecondition(
        "displacement field: the system is singular (a part of the mesh that the Laplacian's "
        "weights do not connect to any target)");
  }
  return DisplacementFieldSolver(std::move(impl));
}

Result<Points3> DisplacementFieldSolver::Solve(const Points3& targets) const {
  const int nv = static_cast<int>(impl_->weights.size());
  if (targets.rows() != nv) {
    return InvalidArgument("displacement field: " + std::to_string(targets.rows()) +
                           " targets for " + std::to_string(nv) + " vertices");
  }
  Eigen::MatrixXd rhs(nv, 3);
  for (int v = 0; v < nv; ++v) {
    const double w = impl_->weights[v];
    if (w == 0) {
      rhs.row(v).setZero();
      continue;
    }
    if (!targets.row(v).allFinite()) {
      return InvalidArgument("displacement field: target of vertex " + std::to_string(v) +
                             " is not finite");
    }
    rhs.row(v) = w * targets.row(v);
  }
  const Eigen::MatrixXd d = impl_->solver.solve(rhs);
  if (impl_->solver.info() != Eigen::Success || !d.allFinite()) {
    return Internal("displacement field: the solve failed (the system is near singular)");
  }
  Points3 out = d;
  return out;
}

Result<Points3> SmoothDisplacementField(const TriMesh& mesh, const Points3& targets,
                                        const Eigen::VectorXd& target_weights, double smoothness,
                                        LaplacianKind kind) {
  MOCAP_ASSIGN_OR_RETURN(const DisplacementFieldSolver solver,
                         DisplacementFieldSolver::Create(mesh, target_weights, smoothness, kind));
  return solver.Solve(targets);
}

}  // namespace mocap
