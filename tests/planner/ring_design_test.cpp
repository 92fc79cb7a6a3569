#include "vitreo/planner/ring_design.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <vector>

namespace vitreo::planner {
namespace {

// Distance between two points of the meridian plane given as (depth, angle).
double meridian_distance(double r1, double a1, double r2, double a2) {
  return std::sqrt(std::max(0.0, r1 * r1 + r2 * r2 - 2.0 * r1 * r2 * std::cos(a1 - a2)));
}

// The safe region of a sphere of radius R through the entry point, seen in the meridian plane:
// the shell of depth r meets the sphere of radius R - m about the centre at
// cos(A) = (r^2 + 2 R m - m^2) / (2 r R).
MeridianWall sphere_wall(double radius, double margin, double top, double* bottom) {
  MeridianWall wall;
  *bottom = 2.0 * radius - margin;
  for (double r = top; r < *bottom; r += 0.05) {
    const double c = (r * r + 2 * radius * margin - margin * margin) / (2 * r * radius);
    wall.depth_mm.push_back(r);
    wall.alpha_rad.push_back(std::acos(std::min(1.0, c)));
  }
  wall.depth_mm.push_back(*bottom);
  wall.alpha_rad.push_back(0.0);
  return wall;
}

// A sphere's section as the planner sees it: lines on the safe surface (margin 0.75), coverage
// up to the margin surface (0.5).
struct SphereSection {
  double top = 3.5, bottom = 0.0, cover_bottom = 0.0;
  MeridianWall wall, cover;
  SphereSection() {
    wall = sphere_wall(10.74, 0.75, top, &bottom);
    cover = sphere_wall(10.74, 0.5, top, &cover_bottom);
  }
};

// Oracle: every point of section k (up to covers[k]) on a grid offset from the design's own
// samples is within the design radius of a site, except a reported remainder. The section's
// sites are the rows' fractions of walls[k] and its wall rings on walls[k], with those of its
// mirror, section k + K/2, across the axis.
double uncovered_fraction_of_section(const CoverageDesign& d,
                                     const std::vector<MeridianWall>& walls,
                                     const std::vector<MeridianWall>& covers, size_t k, double top,
                                     double bottom, double radius,
                                     std::pair<double, double> needless = {1.0, 0.0}) {
  const size_t n = walls.size(), m = (k + n / 2) % n;
  std::vector<std::pair<double, double>> sites;  // (depth, angle), mirrored ones negative
  for (size_t j = 0; j < d.rows.size(); ++j) {
    const RowDesign& row = d.rows[j];
    std::vector<double> fractions;
    if (row.outer_line) fractions.push_back(1.0);
    for (double a : row.site_alpha_rad) fractions.push_back(a / row.wall_alpha_rad);
    if (row.centre_site) fractions.push_back(0.0);
    for (double f : fractions) {
      sites.emplace_back(row.depth_mm, f * walls[k].alpha_at(row.depth_mm));
      sites.emplace_back(row.depth_mm, -f * walls[m].alpha_at(row.depth_mm));
    }
    for (double w : d.wall_rings[j]) {
      sites.emplace_back(w, walls[k].alpha_at(w));
      sites.emplace_back(w, -walls[m].alpha_at(w));
    }
  }
  double total = 0.0, missed = 0.0;
  for (double r = top + 0.0137; r < bottom; r += 0.071) {
    for (double u = 0.0231; u < covers[k].alpha_at(r) * r; u += 0.071) {
      const double a = u / r, w = std::sin(a);  // weight of the ring through this point
      if (a >= needless.first && a <= needless.second) continue;
      total += w;
      bool hit = false;
      for (const auto& [z, b] : sites) hit = hit || meridian_distance(r, a, z, b) <= radius + 1e-9;
      if (!hit) missed += w;
    }
  }
  return missed / total;
}

// One round section: lines on `wall`, coverage up to `cover`.
double uncovered_fraction(const CoverageDesign& d, const MeridianWall& wall,
                          const MeridianWall& cover, double top, double bottom, double radius) {
  return uncovered_fraction_of_section(d, {wall}, {cover}, 0, top, bottom, radius);
}

TEST(RingDesign, CoversTheSectionOfASphere) {
  double bottom = 0.0;
  const double top = 3.5;
  const MeridianWall wall = sphere_wall(10.74, 0.75, top, &bottom);
  DesignOptions o;
  o.design_radius_mm = 0.98;
  o.measure_line_shares = true;
  const CoverageDesign d = design_rings(wall, top, bottom, o);
  ASSERT_GE(d.rows.size(), 10u);
  // Layers no more than the configured spacing apart, the first just below the trocar.
  EXPECT_NEAR(d.rows.front().depth_mm, top + o.first_row_below_top_mm, 1e-9);
  for (size_t j = 1; j < d.rows.size(); ++j) {
    EXPECT_LE(d.rows[j].depth_mm - d.rows[j - 1].depth_mm, o.layer_spacing_mm + 1e-9);
  }
  EXPECT_LT(d.uncovered_volume_mm3, 1e-3 * d.volume_mm3);
  EXPECT_LT(uncovered_fraction(d, wall, wall, top, bottom, o.design_radius_mm), 1e-3);
  // The shares of the kinds of line add up to the covered volume and the rings' length. Every
  // layer has rings inside its outer line, so no outer line is run (half its sweep would fall
  // beyond the wall); no kind gets more per mm than the hexagonal limit.
  const double shared =
      d.outer_share.volume_mm3 + d.interior_share.volume_mm3 + d.wall_ring_share.volume_mm3;
  EXPECT_NEAR(shared, d.volume_mm3 - d.uncovered_volume_mm3, 1e-9 * d.volume_mm3);
  EXPECT_NEAR(d.outer_share.length_mm + d.interior_share.length_mm + d.wall_ring_share.length_mm,
              d.ring_length_mm, 1e-9 * d.ring_length_mm);
  for (const RowDesign& row : d.rows) {
    EXPECT_FALSE(row.outer_line) << row.depth_mm;
    ASSERT_FALSE(row.site_alpha_rad.empty()) << row.depth_mm;
    EXPECT_LT(row.site_alpha_rad.front(), row.wall_alpha_rad) << row.depth_mm;
  }
  EXPECT_EQ(d.outer_share.length_mm, 0.0);
  const double hexagonal = hexagonal_sweep_mm2(o.design_radius_mm);
  const double interior = d.interior_share.volume_mm3 / d.interior_share.length_mm;
  EXPECT_LT(interior, hexagonal);
  EXPECT_GT(interior, 0.5 * hexagonal);
}

TEST(RingDesign, LayersThatCoverTheirOwnBandNeedLessRing) {
  // Left to the next layer, the samples just below a layer pin the next layer's sites under
  // this one's gaps; as the fan widens with depth, sites are added between them and the
  // density ratchets up from layer to layer. A layer that covers its own band (0.5 mm below
  // it) leaves the next free to space its sites: on this sphere 5 % less ring (2186 against
  // 2307 mm), interior rings 0.83 of the hexagonal limit instead of 0.78.
  const SphereSection x;
  DesignOptions o;
  o.design_radius_mm = 0.98;
  o.measure_line_shares = true;
  const CoverageDesign own = design_rings(x.wall, x.top, x.bottom, o, &x.cover);
  o.own_band_mm = 0.0;  // only what no deeper layer can reach
  const CoverageDesign pinned = design_rings(x.wall, x.top, x.bottom, o, &x.cover);
  for (const CoverageDesign* d : {&own, &pinned}) {
    EXPECT_LT(uncovered_fraction(*d, x.wall, x.cover, x.top, x.cover_bottom, o.design_radius_mm),
              1e-3);
  }
  const double hexagonal = hexagonal_sweep_mm2(o.design_radius_mm);
  const double own_yield = own.interior_share.volume_mm3 / own.interior_share.length_mm;
  const double pinned_yield = pinned.interior_share.volume_mm3 / pinned.interior_share.length_mm;
  EXPECT_LT(own.ring_length_mm, 0.97 * pinned.ring_length_mm)
      << own.ring_length_mm << " vs " << pinned.ring_length_mm;
  EXPECT_GT(own_yield, 0.8 * hexagonal) << own_yield << " vs " << pinned_yield;
}

TEST(RingDesign, CoversTheMarginBandBeyondTheLines) {
  // Lines on the safe surface, coverage up to the margin surface beyond them.
  const SphereSection x;
  DesignOptions o;
  o.design_radius_mm = 0.98;
  const CoverageDesign d = design_rings(x.wall, x.top, x.bottom, o, &x.cover);
  for (const RowDesign& row : d.rows) {
    EXPECT_NEAR(row.wall_alpha_rad, x.wall.alpha_at(row.depth_mm), 1e-12);  // lines stay inside
  }
  EXPECT_LT(uncovered_fraction(d, x.wall, x.cover, x.top, x.cover_bottom, o.design_radius_mm),
            1e-3);
}

TEST(RingDesign, FarFromTheFanTheStabbingIsNearlyHexagonal) {
  // A wide slab far from the entry point (the shells are nearly flat there): the designed lines
  // approach the hexagonal covering (sqrt(3) r apart, layers 1.5 r apart: area 2.598 r^2 per
  // line) once away from the boundary.
  const double z0 = 1000.0, width = 30.0, rd = 0.98;
  MeridianWall wall;
  for (double r = z0 - 0.2; r <= z0 + 16.0; r += 0.05) {
    wall.depth_mm.push_back(r);
    wall.alpha_rad.push_back(width / z0);
  }
  DesignOptions o;
  o.design_radius_mm = rd;
  o.layer_spacing_mm = 1.5 * rd;
  const CoverageDesign d = design_rings(wall, z0 - 0.2, z0 + 15.5, o);
  int sites = 0;
  for (const RowDesign& row : d.rows)
    sites += 1 + static_cast<int>(row.site_alpha_rad.size()) + (row.centre_site ? 1 : 0);
  const double area = width * 15.7;
  const double per_site = area / sites;
  EXPECT_GT(per_site, 0.8 * 2.598 * rd * rd) << sites << " sites";
  EXPECT_LT(uncovered_fraction(d, wall, wall, z0 - 0.2, z0 + 15.5, rd), 1e-3);
}

// A cone of constant angle about c from top to bottom depth.
MeridianWall cone_wall(double top_mm, double bottom_mm, double angle_rad) {
  MeridianWall wall;
  for (double r = top_mm; r <= bottom_mm; r += 0.5) {
    wall.depth_mm.push_back(r);
    wall.alpha_rad.push_back(angle_rad);
  }
  return wall;
}

TEST(RingDesign, InAConeTheRingsAloneComeToOneAndAHalfTimesTheVolumeBound) {
  // A section with as little in the way as a section can have: a cone of constant angle (no
  // bowl, no shelf), sites allowed on its wall, no lens, no joins. The rings' length against
  // V / (pi r_c^2), r_c = 1 mm, is then what the stabbing alone costs: 1.50 (docs/planner.md,
  // "Known limits"). No covering can go below V / (pi r_d^2): the tubes hold what they cover.
  const double top = 3.0, bottom = 20.0, cone_rad = 0.6, cleaning_radius = 1.0;
  const MeridianWall wall = cone_wall(top, bottom, cone_rad);
  DesignOptions o;  // r_d 0.98: the cleaning radius less the slack
  o.measure_line_shares = true;
  const CoverageDesign d = design_rings(wall, top, bottom, o);
  EXPECT_LT(uncovered_fraction(d, wall, wall, top, bottom, o.design_radius_mm), 1e-3);
  const double bound = d.volume_mm3 / (M_PI * cleaning_radius * cleaning_radius);
  EXPECT_GT(d.ring_length_mm, bound * std::pow(cleaning_radius / o.design_radius_mm, 2));
  EXPECT_NEAR(d.ring_length_mm / bound, 1.50, 0.02);
  // The interior rings sweep 84 % of the hexagonal pattern's yield.
  const double interior = d.interior_share.volume_mm3 / d.interior_share.length_mm;
  EXPECT_NEAR(interior / hexagonal_sweep_mm2(o.design_radius_mm), 0.84, 0.02);
}

TEST(RingDesign, TheThesisLayoutInTheSameConeIsTwoAndAHalfTimesAsLong) {
  // The baseline of the benchmark's --thesis-layout: layers 1 mm apart, each running its outer
  // line and rings 1 mm apart inwards along the shell, and the centre. In the cone above it
  // covers (a square pattern of spacing s needs discs of s / sqrt(2) only), at 3.64 times the
  // bound: 3.2 for the square pattern's rings, the rest for the outer lines on the wall, more
  // than half of whose sweep falls beyond it or is swept again. That is 2.42 times the covering
  // design's rings.
  const double top = 3.0, bottom = 20.0, cone_rad = 0.6, cleaning_radius = 1.0;
  const MeridianWall wall = cone_wall(top, bottom, cone_rad);
  DesignOptions o;
  o.thesis_layout = true;
  o.layer_spacing_mm = cleaning_radius;
  o.measure_line_shares = true;
  const CoverageDesign d = design_rings(wall, top, bottom, o);

  ASSERT_FALSE(d.rows.empty());
  for (size_t j = 0; j < d.rows.size(); ++j) {
    const RowDesign& row = d.rows[j];
    if (j > 0) {
      EXPECT_LE(row.depth_mm - d.rows[j - 1].depth_mm, cleaning_radius + 1e-12);
    }
    EXPECT_TRUE(row.outer_line);
    EXPECT_TRUE(row.centre_site);
    double previous_mm = row.wall_alpha_rad * row.depth_mm;
    for (const double a : row.site_alpha_rad) {  // from the wall inwards, 1 mm apart
      EXPECT_NEAR(previous_mm - a * row.depth_mm, cleaning_radius, 1e-9);
      previous_mm = a * row.depth_mm;
    }
    EXPECT_LT(previous_mm, o.centre_site_mm + cleaning_radius);
    EXPECT_GE(previous_mm, o.centre_site_mm);
  }
  EXPECT_TRUE(d.wall_rings.empty() || std::all_of(d.wall_rings.begin(), d.wall_rings.end(),
                                                  [](const auto& w) { return w.empty(); }));
  EXPECT_LT(uncovered_fraction(d, wall, wall, top, bottom, o.design_radius_mm), 1e-3);
  const double bound = d.volume_mm3 / (M_PI * cleaning_radius * cleaning_radius);
  EXPECT_NEAR(d.ring_length_mm / bound, 3.64, 0.03);
  // The square pattern's rings sweep 1 mm^2 per mm of ring; the outer lines less than half.
  EXPECT_NEAR(d.interior_share.volume_mm3 / d.interior_share.length_mm, 0.98, 0.03);
  EXPECT_LT(d.outer_share.volume_mm3 / d.outer_share.length_mm, 0.5);
  DesignOptions covering;
  const double covering_mm = design_rings(wall, top, bottom, covering).ring_length_mm;
  EXPECT_NEAR(d.ring_length_mm / covering_mm, 2.42, 0.03);
}

TEST(RingDesign, CoversEverySectionOfAnUnevenCap) {
  // A sphere's cap whose outer angle is 30 % narrower towards heading pi, where the wall also
  // has a pocket between two layers (0.1 rad wider from 15.0 to 15.7 mm): every layer's outer
  // line stays inside it, as where a shell grazes a staphyloma's shelf.
  double bottom = 0.0;
  const double top = 3.5;
  const MeridianWall round = sphere_wall(10.74, 0.75, top, &bottom);
  const int headings = 16;
  std::vector<MeridianWall> walls(headings);
  for (int k = 0; k < headings; ++k) {
    const double narrow = 0.5 * (1.0 - std::cos(2.0 * M_PI * k / headings));  // 0 .. 1 at pi
    for (size_t i = 0; i < round.depth_mm.size(); ++i) {
      const double r = round.depth_mm[i];
      const double pocket = r > 15.0 && r < 15.7 ? 0.1 * narrow : 0.0;
      walls[static_cast<size_t>(k)].depth_mm.push_back(r);
      walls[static_cast<size_t>(k)].alpha_rad.push_back(round.alpha_rad[i] * (1.0 - 0.3 * narrow) +
                                                        pocket);
    }
  }
  DesignOptions o;
  o.design_radius_mm = 0.98;
  o.wall_ring_min_yield_mm2 = 0.0;  // every wall ring a sample needs
  const CoverageDesign d = design_rings(walls, top, bottom, o);
  EXPECT_LT(d.uncovered_volume_mm3, 1e-3 * d.volume_mm3);
  for (size_t k = 0; k < walls.size(); ++k) {
    EXPECT_LT(uncovered_fraction_of_section(d, walls, walls, k, top, bottom, o.design_radius_mm),
              2e-3)
        << "section " << k;
  }
  // The design of the widest section alone does not cover the narrow ones.
  const CoverageDesign widest = design_rings(walls[0], top, bottom, o);
  double worst = 0.0;
  for (size_t k = 0; k < walls.size(); ++k) {
    worst = std::max(worst, uncovered_fraction_of_section(widest, walls, walls, k, top, bottom,
                                                          o.design_radius_mm));
  }
  EXPECT_GT(worst, 5e-3);
}

TEST(RingDesign, LeavesOutWhatNeedsNoCoverAndCoversTheRest) {
  // The lens cone cuts the sections at headings near 0 beyond 0.5 rad: the design covers the
  // rest of every section with less ring than the design that covers everything.
  double bottom = 0.0;
  const double top = 3.5;
  const MeridianWall round = sphere_wall(10.74, 0.75, top, &bottom);
  const size_t headings = 16;
  const std::vector<MeridianWall> walls(headings, round);
  DesignOptions o;
  o.design_radius_mm = 0.98;
  const CoverageDesign all = design_rings(walls, top, bottom, o);
  o.needless_alpha_rad.assign(headings, {1.0, 0.0});
  for (size_t k : {headings - 2, headings - 1, size_t{0}, size_t{1}, size_t{2}})
    o.needless_alpha_rad[k] = {0.5, M_PI};
  const CoverageDesign cut = design_rings(walls, top, bottom, o);
  // The share of a section's swept volume beyond 0.5 rad, integrated independently (the
  // polar area element r dr da, swept over 2 pi r sin(a)).
  double beyond = 0.0, whole = 0.0;
  for (double r = top + 0.0005; r < bottom; r += 0.001) {
    const double amax = round.alpha_at(r);
    for (double a = 0.0005; a < amax; a += 0.001) {
      const double w = r * r * std::sin(a);
      whole += w;
      if (a >= 0.5) beyond += w;
    }
  }
  const double cut_share = 5.0 / 16.0 * beyond / whole;
  EXPECT_NEAR(cut.volume_mm3, all.volume_mm3 * (1.0 - cut_share), 0.01 * all.volume_mm3);
  EXPECT_LT(cut.uncovered_volume_mm3, 1e-3 * cut.volume_mm3);
  // The rings' length counts only what lies outside the cut, and it shrinks with the volume.
  EXPECT_LT(cut.ring_length_mm, (1.0 - 0.5 * cut_share) * all.ring_length_mm);
  for (size_t k = 0; k < headings; ++k) {
    EXPECT_LT(uncovered_fraction_of_section(cut, walls, walls, k, top, bottom, o.design_radius_mm,
                                            o.needless_alpha_rad[k]),
              1e-3)
        << "section " << k;
  }
}

}  // namespace
}  // namespace vitreo::planner
