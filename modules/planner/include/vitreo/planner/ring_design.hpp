#pragma once
// Where the lines of each layer go: a covering design in the meridian plane (docs/planner.md).
//
// Every layer's lines are rings about the centre direction c (offsets of its outer line). A
// meridian half-plane (through the entry point, containing c, at heading theta) meets every
// ring of every layer in one point, so a point P of the working volume is within r of the
// path if, in P's own meridian plane, it is within r of one of those points (the ring passes
// through the plane there). The design therefore covers the 2-D section
//   M = { (r, a) : top <= r <= bottom, 0 <= a <= A(r) }     (polar: depth r, angle a from c)
// by discs of radius r_d = r_c - design slack centred at "sites" (r_j, a) on the layer depths
// r_j, plus wall sites (w, A(w)) on the wall itself, where A(r) is the wall's angle (the outer
// line) at depth r. The axis a = 0 is a mirror (the plane continues at theta + pi).
//
// The outer line's angle depends on the heading (the cap is not round where the retina is not:
// a staphyloma, a tilted globe), and every ring is the outer line scaled towards c by a fixed
// fraction f. So the design is made on K sections at uniform headings theta_k = 2 pi k / K at
// once, each with its own wall A_k: a site (z, f) lies at f A_k(z) in section k, a wall ring of
// depth w at A_k(w), and the mirror of section k is section k + K/2. A section of one
// profile alone (the widest, say) proves nothing for the others: where a cap narrows fast
// between two layers in some headings only, the wall there forms a shelf that the widest
// section does not have.
//
// Construction (all on samples of every section, h apart):
//  1. Wall rings: a sample that no layer can reach inside its own free part [0, A_k(r_j)] is
//     covered by an extra ring on the wall at an intermediate depth w (the outer line of the
//     shell w); their depths are a minimum stabbing of the samples' admissible w-intervals.
//  2. Layers top to bottom: layer j must cover every still-uncovered sample that no deeper
//     layer can reach (r <= r_{j+1} - r_d) or that lies less than own_band_mm below it, each
//     giving an interval of admissible site
//     fractions [a - delta, a + delta] / A_k(r_j) clipped to [0, 1], with cos(delta) =
//     (r^2 + r_j^2 - r_d^2) / (2 r r_j). The fewest sites stabbing all intervals (sweep from
//     the wall inwards) are placed; that is optimal per layer and reproduces the staggered
//     hexagonal pattern (layer spacing 1.5 r_d, line spacing sqrt(3) r_d) where the geometry
//     allows, bending it where the fan of the shells or the wall does not. The outer line
//     itself is a site only where a layer needs no other ring: the outermost ring of the
//     stabbing lies inside it, where less of its sweep falls beyond the cover.
//  3. Sites whose every sample another site covers too are dropped, longest rings first.
//  4. Wall rings that cover too little alone per mm of their length are dropped, the poorest
//     first (the cleanup tour visits what they would have covered).
// Samples that no site can cover are reported (their swept volume), not hidden. Samples a
// section need not cover (inside the lens cone: DesignOptions::needless_alpha_rad) weigh
// nothing and ask for no site, and a ring's length leaves out its arcs there (the path does).

#include <cmath>
#include <utility>
#include <vector>

namespace vitreo::planner {

/// The wall profile: angle A(r) of the outer line at increasing depths.
struct MeridianWall {
  std::vector<double> depth_mm;
  std::vector<double> alpha_rad;
  /// Linear interpolation; 0 outside the sampled depths.
  double alpha_at(double depth_mm) const;
};

struct DesignOptions {
  double design_radius_mm = 0.98;       // r_d: the cleaning radius less a slack
  double sample_mm = 0.05;              // spacing of the samples of M
  double centre_site_mm = 0.5;          // a site closer than this to the axis (arc) is the centre
  double first_row_below_top_mm = 0.1;  // first layer this far below the top (trocar end)
  double last_row_above_bottom_mm = 0.55;  // last layer this far above the deepest point
  double layer_spacing_mm = 1.4;           // uniform layers at most this far apart
  // A layer covers what is left down to this far below itself, even where the next layer could
  // reach it. Left to the next layer, the samples just below this one pin its sites under this
  // layer's gaps; as the fan of the shells widens with depth the next layer must then add sites
  // between them, and the density only grows from layer to layer (interior rings swept 1.79
  // mm^2 per mm on the emmetropic eye instead of 1.9).
  double own_band_mm = 0.5;
  // A wall ring must cover at least this much volume that nothing else covers per mm of its
  // length (a line of the hexagonal pattern: 2.6 r_d^2, about 2.5 mm^2).
  double wall_ring_min_yield_mm2 = 0.05;
  bool measure_line_shares = false;  // fill CoverageDesign's *_share volumes (a diagnostic)
  // The thesis's layout instead of a covering design, as a baseline for the benchmark: every
  // layer runs its outer line and rings scaled inwards from it, layer_spacing_mm apart along
  // the widest heading (the thesis: both spacings r_c), down to the centre. No wall rings,
  // no covering argument (what it leaves is reported as uncovered).
  bool thesis_layout = false;
  // Per section (empty: none): the angles [first, second] (rad) that need no cover there, the
  // lens cone's cut of the section (the cone's apex is the entry point, so the cut is the same
  // at every depth).
  std::vector<std::pair<double, double>> needless_alpha_rad;
};

// Angles are those of the widest section at the row's depth: a site's fraction of its outer
// line is site_alpha_rad / wall_alpha_rad.
struct RowDesign {
  double depth_mm = 0.0;
  double wall_alpha_rad = 0.0;         // the outer line
  bool outer_line = false;             // the outer line is a site (the layer needs no other ring)
  std::vector<double> site_alpha_rad;  // the other sites, from the wall inwards
  bool centre_site = false;            // a site on the axis (the layer visits c)
};

/// What one kind of line of a design costs and yields: the rings' length, and the swept volume
/// they cover, each sample shared equally among the sites covering it. volume / length is the
/// kind's efficiency in mm^2: the hexagonal covering of the plane reaches pi r_d^2 / 1.2092
/// (2.50 mm^2 at r_d = 0.98 mm), the least any covering by parallel lines needs (Kershner).
struct LineShare {
  double length_mm = 0.0;
  double volume_mm3 = 0.0;
};

/// What a line of the hexagonal covering by discs of radius r sweeps per mm of its length
/// [mm^2]: pi r^2 over the plane's thinnest covering density, 1.2092 (Kershner).
inline double hexagonal_sweep_mm2(double radius_mm) {
  return M_PI * radius_mm * radius_mm / 1.2092;
}

struct CoverageDesign {
  std::vector<RowDesign> rows;
  /// wall_rings[j]: depths of the wall rings between row j and row j + 1 (the last entry:
  /// below the last row).
  std::vector<std::vector<double>> wall_rings;
  // Swept about the axis (2 pi r sin(a) dA, averaged over the sections).
  double volume_mm3 = 0.0;            // of M
  double uncovered_volume_mm3 = 0.0;  // of samples no site covers
  double ring_length_mm = 0.0;        // of all rings (the same average)
  // Lengths always; volumes with DesignOptions::measure_line_shares. Interior: with the centre
  // visits.
  LineShare outer_share, interior_share, wall_ring_share;
};

/// The design's rows (the layers' depths) between top and bottom depth: uniform, no more than
/// options.layer_spacing_mm apart, the last one near the bottom. They depend on nothing else,
/// so the layers' outer lines can be found while the rings are designed.
std::vector<double> design_rows(double top_mm, double bottom_mm, const DesignOptions& options);

/// The design over the sections between top and bottom depth (rows: design_rows). `walls[k]` is the
/// wall at heading 2 pi k / K: where the outer lines (sites) are, on the safe surface; `covers` (if
/// given, one per heading) bound what must be covered, farther out (the margin surface: the
/// tip centre cannot go there, but the cleaning sphere reaches it). K is 1 (a round cap) or
/// even; throws std::invalid_argument otherwise.
CoverageDesign design_rings(const std::vector<MeridianWall>& walls, double top_mm, double bottom_mm,
                            const DesignOptions& options,
                            const std::vector<MeridianWall>* covers = nullptr);
/// A round cap: one section.
CoverageDesign design_rings(const MeridianWall& wall, double top_mm, double bottom_mm,
                            const DesignOptions& options, const MeridianWall* cover = nullptr);

}  // namespace vitreo::planner
