// Mesh Laplacians and smooth per-vertex fields regularised by them (the displacement field that
// personalises a template surface).
#pragma once

#include <memory>

#include <Eigen/Sparse>

#include "model/geometry.h"
#include "model/status.h"

namespace mocap {

// Edge weights w_ij of a Laplacian.
enum class LaplacianKind {
  kUniform,           // w_ij = 1: the graph Laplacian, blind to geometry
  kCotangent,         // w_ij = (cot a_ij + cot b_ij) / 2, the angles opposite edge ij; linear
                      // functions on a flat mesh are in its kernel; negative across obtuse angles
  kClampedCotangent,  // the cotangent weights with negative ones set to 0 (a positive, monotone
                      // operator; loses linear precision only where a weight was negative)
};

const char* LaplacianKindName(LaplacianKind kind);

// The #V by #V symmetric positive semi-definite Laplacian: L_ij = -w_ij for every edge ij,
// L_ii = sum_j w_ij, so that (L x)_i = sum_j w_ij (x_i - x_j). Vertices that no face uses have
// empty rows. Constants are in its kernel.
Eigen::SparseMatrix<double> MeshLaplacian(const TriMesh& mesh, LaplacianKind kind);

// The row-normalised Laplacian D^-1 L (D = diag(L)): (L x)_i = x_i minus the w-weighted mean of
// its neighbours, dimensionless and independent of the mesh's scale. Rows whose weights sum to
// zero (unused vertices, or all weights clamped away) are empty.
Eigen::SparseMatrix<double> NormalizedMeshLaplacian(const TriMesh& mesh, LaplacianKind kind);

// Solves for smooth displacement fields over one mesh with fixed target weights, factorising the
// system once so that many target sets can be solved cheaply:
//   minimise  sum_i w_i |d_i - t_i|^2 + smoothness * sum_i |(N d)_i|^2
// with N = NormalizedMeshLaplacian(mesh, kind): the normal equations (W + s N^T N) d = W t.
// Constant fields are in N's kernel, so a constant target field is reproduced exactly.
class DisplacementFieldSolver {
 public:
  //   target_weights  #V non-negative weights w_i (0: no target at vertex i); every connected
  //                   component of the mesh needs one positive weight for the field to be unique
  //   smoothness      s >= 0, dimensionless (the weight of one vertex's roughness relative to a
  //                   unit target weight); 0 only if every weight is positive
  static Result<DisplacementFieldSolver> Create(
      const TriMesh& mesh, const Eigen::VectorXd& target_weights, double smoothness,
      LaplacianKind kind = LaplacianKind::kClampedCotangent);

  DisplacementFieldSolver(DisplacementFieldSolver&&) noexcept;
  DisplacementFieldSolver& operator=(DisplacementFieldSolver&&) noexcept;
  ~DisplacementFieldSolver();

  // The field d (#V by 3) for targets t (#V by 3; rows of zero weight are ignored).
  Result<Points3> Solve(const Points3& targets) const;

 private:
  struct Impl;
  explicit DisplacementFieldSolver(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

// One-off DisplacementFieldSolver::Create(...) and Solve(targets).
Result<Points3> SmoothDisplacementField(const TriMesh& mesh, const Points3& targets,
                                        const Eigen::VectorXd& target_weights, double smoothness,
                                        LaplacianKind kind = LaplacianKind::kClampedCotangent);

}  // namespace mocap
