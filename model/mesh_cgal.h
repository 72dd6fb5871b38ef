// Checks and repairs of triangle surfaces: topology, orientation, self-intersection, isotropic
// remeshing, connected components and hole filling (CGAL's Polygon Mesh Processing inside).
//
// Definitions used throughout: an edge is an unordered pair of vertices used by a face; vertices
// that no face uses are ignored; two faces are connected when they share an edge.
#pragma once

#include <functional>

#include "model/geometry.h"
#include "model/status.h"

namespace mocap {

// True if the mesh has faces and no boundary: every edge is used by at least two faces.
bool IsClosed(const TriMesh& mesh);

// True if the mesh is an oriented 2-manifold, with or without boundary: indices are in range,
// no face repeats a vertex, every edge is used by one or two faces and, if two, in opposite
// directions, and the faces around every vertex form a single fan.
bool IsTwoManifold(const TriMesh& mesh);

// V - E + F over the vertices that faces use (2 for a sphere, 0 for a torus, 2 - 2g in general
// for one closed surface of genus g).
int EulerCharacteristic(const TriMesh& mesh);

// Number of edge-connected components of faces.
int CountConnectedComponents(const TriMesh& mesh);

// True if two faces that are not neighbours (sharing an edge or a vertex) intersect, or if a face
// is degenerate (zero area). Non-manifold input is tested as a triangle soup.
bool DoesSelfIntersect(const TriMesh& mesh);

// True if the mesh is a closed oriented 2-manifold and every connected component encloses a
// positive signed volume (its faces turn counter-clockwise seen from outside). A hollow shell's
// inner surface, correctly facing inwards, therefore counts as not outward.
bool IsOutwardOriented(const TriMesh& mesh);

// Moves a point onto a target surface (e.g. a closest-point query or a Newton step on an
// implicit function).
using SurfaceProjection = std::function<Vec3(const Vec3&)>;

// Isotropic remeshing (Botsch & Kobbelt 2004, as in CGAL::Polygon_mesh_processing): splits,
// collapses, flips and tangential relaxation towards edges of `target_edge_length` (metres),
// `iterations` times, projecting moved vertices back onto the input surface. The input must be
// an oriented 2-manifold triangle mesh; boundaries stay boundaries.
Result<TriMesh> IsotropicRemesh(const TriMesh& mesh, double target_edge_length, int iterations);
// The same, but vertices are projected with `project` instead of onto the input triangles (no
// search tree is built over the input); `project` must not be empty.
Result<TriMesh> IsotropicRemesh(const TriMesh& mesh, double target_edge_length, int iterations,
                                const SurfaceProjection& project);

// A fast first reduction of a dense surface (e.g. an iso-surface before IsotropicRemesh): edges
// shorter than min_edge_length (metres) are collapsed to their midpoints, in passes over the mesh,
// unless the collapse would change the topology (the link condition; no vertex is left with
// fewer than 3 neighbours), create an edge longer than max_edge_length, or turn a face's normal
// by more than 60 degrees. The input must be an oriented 2-manifold; so is the result, with the
// same Euler characteristic and components.
Result<TriMesh> CollapseShortEdges(const TriMesh& mesh, double min_edge_length,
                                   double max_edge_length);

// The connected components whose enclosed volume (absolute signed volume of their faces) is at
// least min_volume_fraction times that of the largest one, with unused vertices dropped. A
// fraction of 1 keeps the largest component (and any of equal volume), 0 keeps everything.
TriMesh KeepLargestComponents(const TriMesh& mesh, double min_volume_fraction);

// Closes every boundary loop of an oriented 2-manifold mesh with a triangulated, refined patch
// whose vertex density matches the surrounding surface.
Result<TriMesh> FillHoles(const TriMesh& mesh);

}  // namespace mocap
