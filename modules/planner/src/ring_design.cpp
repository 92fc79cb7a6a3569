#include "vitreo/planner/ring_design.hpp"

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <limits>
#include <stdexcept>
#include <utility>

namespace vitreo::planner {
namespace {

// Half-width of the admissible site angles on a row of depth z for a sample at (r, a):
// a site (z, a') covers it iff |a - a'| <= delta. NaN if the row cannot reach the sample.
double half_width(double r, double z, double radius) {
  if (std::abs(r - z) > radius) return std::nan("");
  const double c = (r * r + z * z - radius * radius) / (2.0 * r * z);
  return std::acos(std::clamp(c, -1.0, 1.0));
}

// Rounding allowance of the triangle inequality that lets the wall scans jump [mm].
constexpr double kJumpSlackMm = 1e-6;

// Samples of one section, h apart.
struct Samples {
  double h = 0.05;
  double top = 0.0;
  std::vector<double> row_r;   // depth of each sample row
  std::vector<int> row_first;  // index of the row's first sample
  std::vector<int> row_count;
  std::vector<double> a, weight;  // per sample
  std::vector<int> covered;       // number of sites covering each sample
  std::vector<char> dead;         // no site can cover it

  int rows() const { return static_cast<int>(row_r.size()); }

  // Whether pred(index) holds for some sample within `radius` of the site (z, a_site) or of the
  // mirror site (z, -a_mirror) of the opposite section; they are visited row by row, in
  // increasing angle, up to the first that it holds for.
  template <typename Pred>
  bool any_in_disc(double z, double a_site, double a_mirror, double radius, Pred pred) const {
    const int i0 = std::max(0, static_cast<int>(std::floor((z - radius - top) / h)) - 1);
    const int i1 = std::min(rows() - 1, static_cast<int>(std::ceil((z + radius - top) / h)) + 1);
    for (int i = i0; i <= i1; ++i) {
      const double r = row_r[static_cast<size_t>(i)];
      const double delta = half_width(r, z, radius);
      if (!std::isfinite(delta)) continue;
      // The samples within delta of the site's angle, and those within delta of the mirror's
      // (-a_mirror: only near the axis), in increasing angle: two index ranges, each a little
      // wider than its interval (a single range from the axis made most of a design's cost).
      const int last = row_count[static_cast<size_t>(i)] - 1;
      const auto index_below = [&](double a) {
        return std::max(0, static_cast<int>(std::floor(a * r / h - 0.5)));
      };
      const auto index_above = [&](double a) {
        return std::min(last, static_cast<int>(std::ceil(a * r / h - 0.5)));
      };
      const int first = row_first[static_cast<size_t>(i)];
      int k = 0;
      const auto visit = [&](int k1) {
        for (; k <= k1; ++k) {
          const double ak = a[static_cast<size_t>(first + k)];
          if ((std::abs(ak - a_site) <= delta || std::abs(ak + a_mirror) <= delta) &&
              pred(static_cast<size_t>(first + k))) {
            return true;
          }
        }
        return false;
      };
      if (delta > a_mirror && visit(index_above(delta - a_mirror))) return true;
      k = std::max(k, index_below(a_site - delta));
      if (visit(index_above(a_site + delta))) return true;
    }
    return false;
  }
};

// Admissible angles of a site on a row (free up to a_max) for a sample at angle a, delta the
// half_width between their depths, with the mirror: [max(0, a - delta), min(a + delta, a_max)],
// empty if lo > hi.
std::pair<double, double> admissible(double delta, double a, double a_max) {
  if (!std::isfinite(delta)) return {1.0, 0.0};
  return {std::max(0.0, a - delta), std::min(a + delta, a_max)};
}

// A site: the ring at depth z and fraction f of the outer line there (f = 1: the outer line or
// a wall ring, f = 0: the centre). In section k it lies at f A_k(z).
struct Site {
  double z, f;
};

// All sections and the counts of the sites covering their samples.
class Sections {
 public:
  // Samples down to the deepest cover, or to bottom without covers.
  Sections(const std::vector<MeridianWall>& walls, const std::vector<MeridianWall>* covers,
           double top, double bottom, double h, double radius,
           const std::vector<std::pair<double, double>>& needless_alpha)
      : walls_(walls),
        radius_(radius),
        needless_(needless_alpha),
        samples_(walls.size()),
        table_(walls.size()),
        along_(walls.size()) {
    for (size_t k = 0; k < walls.size(); ++k) {
      for (double w = top; w <= bottom + kTableStepMm; w += kTableStepMm) {
        const double alpha = walls[k].alpha_at(w);
        const double depth = top + kTableStepMm * static_cast<double>(table_[k].size());
        const WallPoint point{alpha, std::cos(alpha), std::sin(alpha), depth};
        along_[k].push_back(table_[k].empty()
                                ? 0.0
                                : along_[k].back() +
                                      (point.in_section() - table_[k].back().in_section()).norm());
        table_[k].push_back(point);
      }
    }
    const double weight_scale = 1.0 / static_cast<double>(walls.size());
    for (size_t k = 0; k < walls.size(); ++k) {
      Samples& s = samples_[k];
      s.h = h;
      s.top = top;
      const MeridianWall& cover = covers ? (*covers)[k] : walls[k];
      const double cover_bottom = covers ? std::max(bottom, cover.depth_mm.back()) : bottom;
      for (double r = top + 0.5 * h; r < cover_bottom; r += h) {
        const double amax = cover.alpha_at(r);
        const int count = static_cast<int>(std::floor(amax * r / h));
        s.row_r.push_back(r);
        s.row_first.push_back(static_cast<int>(s.a.size()));
        s.row_count.push_back(count);
        for (int i = 0; i < count; ++i) {
          const double a = (i + 0.5) * h / r;
          s.a.push_back(a);
          s.weight.push_back(weight_scale * h * h * 2.0 * M_PI * r * std::sin(a));
        }
      }
      s.covered.assign(s.a.size(), 0);
      s.dead.assign(s.a.size(), 0);
      for (size_t i = 0; i < s.a.size(); ++i) {
        if (!needless(k, s.a[i])) continue;
        s.weight[i] = 0.0;
        s.covered[i] = kNeedless;
      }
    }
  }

  // The cover count of a sample that needs none: never uncovered, never unique.
  static constexpr int kNeedless = 1 << 24;
  bool needless(size_t k, double a) const {
    return k < needless_.size() && a >= needless_[k].first && a <= needless_[k].second;
  }
  size_t count() const { return samples_.size(); }
  Samples& operator[](size_t k) { return samples_[k]; }
  const Samples& operator[](size_t k) const { return samples_[k]; }
  double alpha(size_t k, double z) const { return walls_[k].alpha_at(z); }
  // The wall of section k at the depths top + i kTableStepMm (i < table_size()), with the
  // cosine and sine of its angle (for the law of cosines without a cosine per pair).
  static constexpr double kTableStepMm = 0.01;
  struct WallPoint {
    double alpha, cos_alpha, sin_alpha;
    double depth_mm;
    Eigen::Vector2d in_section() const { return depth_mm * Eigen::Vector2d(cos_alpha, sin_alpha); }
  };
  size_t table_size() const { return table_.front().size(); }
  // The first tabulated point after t at least length_mm along section k's wall from it, and
  // the last one before t (at least t + 1 and at most t - 1).
  size_t ahead(size_t k, size_t t, double length_mm) const {
    const std::vector<double>& along = along_[k];
    const auto from = along.begin() + static_cast<std::ptrdiff_t>(t + 1);
    return static_cast<size_t>(std::lower_bound(from, along.end(), along[t] + length_mm) -
                               along.begin());
  }
  size_t behind(size_t k, size_t t, double length_mm) const {
    const std::vector<double>& along = along_[k];
    const auto to = along.begin() + static_cast<std::ptrdiff_t>(t);
    const auto after = std::upper_bound(along.begin(), to, along[t] - length_mm);
    return after == along.begin() ? 0 : static_cast<size_t>(after - along.begin()) - 1;
  }
  const WallPoint& tabulated(size_t k, size_t i) const { return table_[k][i]; }
  double alpha(size_t k, const Site& site) const { return site.f * alpha(k, site.z); }
  double widest(double z) const {
    double a = 0.0;
    for (const MeridianWall& w : walls_) a = std::max(a, w.alpha_at(z));
    return a;
  }
  size_t mirror(size_t k) const { return (k + samples_.size() / 2) % samples_.size(); }

  void mark(const Site& site) { add(site, 1); }
  void unmark(const Site& site) { add(site, -1); }
  // True if every sample the site covers is covered by another site too: unique_volume_mm3 is
  // 0 (its weights are >= 0), found at the first sample only this site covers.
  bool redundant(const Site& site) const {
    return !any_covered(site, [&](size_t k, size_t i) {
      return samples_[k].covered[i] == 1 && samples_[k].weight[i] > 0.0;
    });
  }
  // Volume of the samples only this site covers (swept, averaged over the sections).
  double unique_volume_mm3(const Site& site) const {
    double v = 0.0;
    for_each_covered(site, [&](size_t k, size_t i) {
      if (samples_[k].covered[i] == 1) v += samples_[k].weight[i];
    });
    return v;
  }
  // Volume of the samples the site covers, each shared equally among the sites covering it.
  double shared_volume_mm3(const Site& site) const {
    double v = 0.0;
    for_each_covered(site, [&](size_t k, size_t i) {
      if (samples_[k].covered[i] > 0) v += samples_[k].weight[i] / samples_[k].covered[i];
    });
    return v;
  }
  // Ring length averaged over the sections, less its arcs in the sections' needless parts
  // (the lens cone cuts them out of the path).
  double ring_length_mm(const Site& site) const {
    double sum = 0.0;
    for (size_t k = 0; k < count(); ++k) {
      const double a = alpha(k, site);
      if (!needless(k, a)) sum += 2.0 * M_PI * site.z * std::sin(a);
    }
    return sum / static_cast<double>(count());
  }

 private:
  // Calls fn(section, sample) for every sample the site covers, in every section.
  template <typename Fn>
  void for_each_covered(const Site& site, Fn fn) const {
    any_covered(site, [&](size_t k, size_t i) {
      fn(k, i);
      return false;
    });
  }
  // Whether pred(section, sample) holds for some sample the site covers (the first ends it).
  template <typename Pred>
  bool any_covered(const Site& site, Pred pred) const {
    for (size_t k = 0; k < count(); ++k) {
      if (samples_[k].any_in_disc(site.z, alpha(k, site), alpha(mirror(k), site), radius_,
                                  [&](size_t i) { return pred(k, i); })) {
        return true;
      }
    }
    return false;
  }
  void add(const Site& site, int delta) {
    for_each_covered(site, [&](size_t k, size_t i) { samples_[k].covered[i] += delta; });
  }

  const std::vector<MeridianWall>& walls_;
  double radius_;
  std::vector<std::pair<double, double>> needless_;
  std::vector<Samples> samples_;
  std::vector<std::vector<WallPoint>> table_;
  std::vector<std::vector<double>> along_;  // length of the tabulated wall up to each point
};

// Fills the design's uncovered volume, ring length and line shares from its sites.
void report_design(const Sections& sections, const std::vector<double>& rows,
                   const DesignOptions& options, CoverageDesign* design) {
  CoverageDesign& out = *design;
  const size_t n_sections = sections.count();
  const size_t n_rows = rows.size();
  for (size_t k = 0; k < n_sections; ++k) {
    const Samples& s = sections[k];
    for (size_t idx = 0; idx < s.a.size(); ++idx) {
      if (!s.covered[idx]) out.uncovered_volume_mm3 += s.weight[idx];
    }
  }
  auto add = [&](LineShare* share, const Site& site) {
    const double length = sections.ring_length_mm(site);
    share->length_mm += length;
    if (options.measure_line_shares) share->volume_mm3 += sections.shared_volume_mm3(site);
    out.ring_length_mm += length;
  };
  for (size_t j = 0; j < n_rows; ++j) {
    const RowDesign& row = out.rows[j];
    if (row.wall_alpha_rad > 0.0) {
      if (row.outer_line) add(&out.outer_share, {rows[j], 1.0});
      for (double a : row.site_alpha_rad)
        add(&out.interior_share, {rows[j], a / row.wall_alpha_rad});
      if (row.centre_site) add(&out.interior_share, {rows[j], 0.0});
    }
    for (double w : out.wall_rings[j]) add(&out.wall_ring_share, {w, 1.0});
  }
}

}  // namespace

double MeridianWall::alpha_at(double depth) const {
  if (depth_mm.empty() || depth < depth_mm.front() || depth > depth_mm.back()) return 0.0;
  const auto it = std::upper_bound(depth_mm.begin(), depth_mm.end(), depth);
  if (it == depth_mm.end()) return alpha_rad.back();
  const size_t i = static_cast<size_t>(it - depth_mm.begin());
  if (i == 0) return alpha_rad.front();
  const double t = (depth - depth_mm[i - 1]) / (depth_mm[i] - depth_mm[i - 1]);
  return std::max(0.0, (1.0 - t) * alpha_rad[i - 1] + t * alpha_rad[i]);
}

CoverageDesign design_rings(const MeridianWall& wall, double top, double bottom,
                            const DesignOptions& options, const MeridianWall* cover) {
  const std::vector<MeridianWall> walls{wall};
  if (!cover) return design_rings(walls, top, bottom, options);
  const std::vector<MeridianWall> covers{*cover};
  return design_rings(walls, top, bottom, options, &covers);
}

std::vector<double> design_rows(double top, double bottom, const DesignOptions& options) {
  std::vector<double> rows;
  const double first = top + options.first_row_below_top_mm;
  const double last = bottom - options.last_row_above_bottom_mm;
  const int gaps =
      std::max(0, static_cast<int>(std::ceil((last - first) / options.layer_spacing_mm - 1e-9)));
  for (int l = 0; l <= gaps; ++l)
    rows.push_back(gaps > 0 ? first + (last - first) * l / gaps : first);
  return rows;
}

CoverageDesign design_rings(const std::vector<MeridianWall>& walls, double top, double bottom,
                            const DesignOptions& options, const std::vector<MeridianWall>* covers) {
  if (walls.empty() || (walls.size() > 1 && walls.size() % 2 != 0) ||
      (covers && covers->size() != walls.size())) {
    throw std::invalid_argument(
        "design_rings: the sections must be one or an even number of uniform headings, with "
        "one cover per wall");
  }
  const std::vector<double> rows = design_rows(top, bottom, options);
  const double rd = options.design_radius_mm;
  Sections sections(walls, covers, top, bottom, options.sample_mm, rd, options.needless_alpha_rad);
  const size_t n_sections = sections.count();
  CoverageDesign out;
  for (size_t k = 0; k < n_sections; ++k) {
    for (double w : sections[k].weight) out.volume_mm3 += w;
  }

  const size_t n_rows = rows.size();
  out.rows.resize(n_rows);
  out.wall_rings.assign(n_rows, {});
  for (size_t j = 0; j < n_rows; ++j) {
    out.rows[j].depth_mm = rows[j];
    out.rows[j].wall_alpha_rad = sections.widest(rows[j]);
  }
  if (options.thesis_layout) {
    for (size_t j = 0; j < n_rows; ++j) {
      RowDesign& row = out.rows[j];
      const double arc_mm = row.wall_alpha_rad * rows[j];
      if (arc_mm <= 0.0) continue;
      row.outer_line = true;
      sections.mark({rows[j], 1.0});
      for (int i = 1; arc_mm - i * options.layer_spacing_mm >= options.centre_site_mm; ++i) {
        const double f = 1.0 - i * options.layer_spacing_mm / arc_mm;
        sections.mark({rows[j], f});
        row.site_alpha_rad.push_back(f * row.wall_alpha_rad);
      }
      sections.mark({rows[j], 0.0});
      row.centre_site = true;
    }
    report_design(sections, rows, options, &out);
    return out;
  }

  // Rows that can reach a sample of section k within their free part there.
  std::vector<std::vector<double>> row_alpha(n_sections, std::vector<double>(n_rows));
  for (size_t k = 0; k < n_sections; ++k) {
    for (size_t j = 0; j < n_rows; ++j) row_alpha[k][j] = sections.alpha(k, rows[j]);
  }
  // half_width between every depth of the samples (the same in every section) and every row:
  // it depends on the two depths only.
  size_t sample_rows = 0, longest = 0;
  for (size_t k = 0; k < n_sections; ++k) {
    if (static_cast<size_t>(sections[k].rows()) > sample_rows) {
      sample_rows = static_cast<size_t>(sections[k].rows());
      longest = k;
    }
  }
  std::vector<double> row_delta(sample_rows * n_rows);
  for (size_t i = 0; i < sample_rows; ++i) {
    for (size_t j = 0; j < n_rows; ++j) {
      row_delta[i * n_rows + j] = half_width(sections[longest].row_r[i], rows[j], rd);
    }
  }
  auto delta_of = [&](int i, size_t j) { return row_delta[static_cast<size_t>(i) * n_rows + j]; };
  auto row_can_cover = [&](size_t k, int i, double a, size_t j) {
    const auto iv = admissible(delta_of(i, j), a, row_alpha[k][j]);
    return iv.first <= iv.second;
  };

  // 1. Wall rings for samples no row can cover.
  struct WallNeed {
    double lo, hi;  // admissible wall-ring depths
  };
  std::vector<WallNeed> needs;
  for (size_t k = 0; k < n_sections; ++k) {
    Samples& s = sections[k];
    for (int i = 0; i < s.rows(); ++i) {
      const double r = s.row_r[static_cast<size_t>(i)];
      for (int q = 0; q < s.row_count[static_cast<size_t>(i)]; ++q) {
        const size_t idx = static_cast<size_t>(s.row_first[static_cast<size_t>(i)] + q);
        if (s.covered[idx]) continue;
        const double a = s.a[idx];
        bool reachable = false;
        for (size_t j = 0; j < n_rows && !reachable; ++j) reachable = row_can_cover(k, i, a, j);
        if (reachable) continue;
        // Wall points (w, A_k(w)) within rd: scan w (the law of cosines with the wall's
        // tabulated cosines and sines: cos(a - aw) without a cosine per pair).
        const double step = Sections::kTableStepMm;
        const auto t0 = static_cast<size_t>(std::max(0.0, std::ceil((r - rd - top) / step)));
        const size_t t1 = std::min(sections.table_size() - 1,
                                   static_cast<size_t>(std::floor((r + rd - top) / step)));
        const double cos_a = std::cos(a), sin_a = std::sin(a);
        auto within = [&](size_t t) {
          const double w = top + step * static_cast<double>(t);
          const Sections::WallPoint& wall = sections.tabulated(k, t);
          if (w > bottom || wall.alpha <= 0.0) return false;
          const double cos_gap = cos_a * wall.cos_alpha + sin_a * wall.sin_alpha;
          return r * r + w * w - 2.0 * r * w * cos_gap <= rd * rd;
        };
        // The admissible depths run from the first wall point within rd to the last. A point
        // at distance d from the sample is followed along the wall by none within rd for
        // d - rd of the wall's length (the triangle inequality): the scans jump that far.
        const Eigen::Vector2d x = r * Eigen::Vector2d(cos_a, sin_a);
        auto jump_mm = [&](size_t t) {
          return (sections.tabulated(k, t).in_section() - x).norm() - rd - kJumpSlackMm;
        };
        size_t first = t0;
        while (first <= t1 && !within(first)) first = sections.ahead(k, first, jump_mm(first));
        if (first > t1) {
          s.dead[idx] = 1;
          continue;
        }
        size_t last = t1;
        while (!within(last)) last = std::max(first, sections.behind(k, last, jump_mm(last)));
        const double lo = top + step * static_cast<double>(first);
        const double hi = top + step * static_cast<double>(last);
        needs.push_back({lo, hi});
      }
    }
  }
  std::sort(needs.begin(), needs.end(),
            [](const WallNeed& x, const WallNeed& y) { return x.hi < y.hi; });
  std::vector<double> rings;
  for (const WallNeed& need : needs) {
    // Sorted by upper end: the last ring is the highest so far, below need.hi.
    if (!rings.empty() && rings.back() >= need.lo) continue;
    rings.push_back(need.hi);
  }
  for (double w : rings) {
    sections.mark({w, 1.0});
    // Assign to the slab it lies in: between rows j and j + 1.
    size_t j = 0;
    while (j + 1 < n_rows && rows[j + 1] <= w) ++j;
    out.wall_rings[j].push_back(w);
  }

  // 2. Rows top to bottom: interval stabbing, in fractions of the outer line, of the samples
  // only this row can still cover.
  for (size_t j = 0; j < n_rows; ++j) {
    const double z = rows[j];
    RowDesign& row = out.rows[j];
    // Fraction intervals of the samples only this row can still cover.
    struct Need {
      double lo, hi;
    };
    auto needs_of_row = [&]() {
      std::vector<Need> must;
      for (size_t k = 0; k < n_sections; ++k) {
        Samples& s = sections[k];
        const double a_wall = row_alpha[k][j];
        for (int i = 0; i < s.rows(); ++i) {
          const double r = s.row_r[static_cast<size_t>(i)];
          if (r > z + rd) break;
          if (r < z - rd) continue;
          for (int q = 0; q < s.row_count[static_cast<size_t>(i)]; ++q) {
            const size_t idx = static_cast<size_t>(s.row_first[static_cast<size_t>(i)] + q);
            if (s.covered[idx] || s.dead[idx]) continue;
            const double a = s.a[idx];
            // Below the layer's own band, what a deeper layer can reach is left to it.
            bool later = false;
            if (r > z + options.own_band_mm) {
              for (size_t m = j + 1; m < n_rows && !later && rows[m] - rd <= r; ++m) {
                later = row_can_cover(k, i, a, m);
              }
            }
            if (later) continue;
            const auto iv = admissible(delta_of(i, j), a, a_wall);
            if (iv.first > iv.second || a_wall <= 0.0) {
              s.dead[idx] = 1;
              continue;
            }
            must.push_back({iv.first / a_wall, iv.second / a_wall});
          }
        }
      }
      return must;
    };
    // Groups of intervals with a common point, swept from the wall inwards (as many groups as
    // the optimal stabbing has stabs), as their common parts.
    auto stab = [](std::vector<Need> must) {
      std::sort(must.begin(), must.end(), [](const Need& x, const Need& y) { return x.lo > y.lo; });
      std::vector<Need> groups;
      Need group{1.0, 0.0};
      for (const Need& need : must) {
        if (group.lo <= group.hi && need.hi >= group.lo) {
          group.lo = std::max(group.lo, need.lo);
          group.hi = std::min(group.hi, need.hi);
          continue;
        }
        if (group.lo <= group.hi) groups.push_back(group);
        group = need;
      }
      if (group.lo <= group.hi) groups.push_back(group);
      return groups;
    };
    auto tiny = [&](double f) { return f * row.wall_alpha_rad * z < options.centre_site_mm; };
    auto place = [&](double f) {
      sections.mark({z, f});
      row.site_alpha_rad.push_back(f * row.wall_alpha_rad);
    };
    // Each site at the middle of its group's common part, so that the next row's gaps stay
    // even. A site close to the axis moves onto it (the layer visits c: a small ring is all
    // turning); what the centre then misses is stabbed again, as far out as each group allows.
    for (const Need& g : stab(needs_of_row())) {
      const double f = 0.5 * (g.lo + g.hi);
      if (!tiny(f)) {
        place(f);
      } else if (!row.centre_site) {
        sections.mark({z, 0.0});
        row.centre_site = true;
      }
    }
    if (row.centre_site) {
      for (const Need& g : stab(needs_of_row()))
        place(tiny(0.5 * (g.lo + g.hi)) ? g.hi : 0.5 * (g.lo + g.hi));
    }
    std::sort(row.site_alpha_rad.begin(), row.site_alpha_rad.end(), std::greater<double>());
    if (row.site_alpha_rad.empty() && row.wall_alpha_rad > 0.0) {
      sections.mark({z, 1.0});
      row.outer_line = true;
    }
  }

  // 3. Drop sites whose every sample another site covers too, longest rings first (every
  // layer keeps one ring: the layer's path runs its outermost).
  {
    struct Candidate {
      double length;
      Site site;
      double alpha;  // an interior site's angle in the row's design
      size_t row;
      int kind;  // 0 interior, 1 centre, 2 wall ring
    };
    std::vector<Candidate> candidates;
    for (size_t j = 0; j < n_rows; ++j) {
      const RowDesign& row = out.rows[j];
      for (double a : row.site_alpha_rad) {
        const Site site{rows[j], a / row.wall_alpha_rad};
        candidates.push_back({sections.ring_length_mm(site), site, a, j, 0});
      }
      if (row.centre_site) candidates.push_back({0.0, {rows[j], 0.0}, 0.0, j, 1});
      for (double w : out.wall_rings[j]) {
        const Site site{w, 1.0};
        candidates.push_back({sections.ring_length_mm(site), site, 0.0, j, 2});
      }
    }
    std::stable_sort(candidates.begin(), candidates.end(),
                     [](const Candidate& x, const Candidate& y) { return x.length > y.length; });
    for (const Candidate& c : candidates) {
      RowDesign& row = out.rows[c.row];
      if (c.kind == 0 && !row.outer_line && row.site_alpha_rad.size() == 1) continue;
      if (!sections.redundant(c.site)) continue;
      sections.unmark(c.site);
      if (c.kind == 0) {
        row.site_alpha_rad.erase(
            std::find(row.site_alpha_rad.begin(), row.site_alpha_rad.end(), c.alpha));
      } else if (c.kind == 1) {
        row.centre_site = false;
      } else {
        auto& rings_j = out.wall_rings[c.row];
        rings_j.erase(std::find(rings_j.begin(), rings_j.end(), c.site.z));
      }
    }
  }

  // 4. Drop wall rings that cover too little alone for their length, the poorest first: a
  // whole loop of the shell for a sliver of one heading's shelf is longer than the cleanup
  // tour's visit of what it would cover. A ring's yield only grows as others go, so one pass
  // in the order of the first yields, each re-measured when its turn comes, is enough.
  {
    struct WallRing {
      double yield;
      size_t row;
      double depth;
    };
    auto yield_of = [&](double depth) {
      const Site site{depth, 1.0};
      const double length = sections.ring_length_mm(site);
      return length > 0.0 ? sections.unique_volume_mm3(site) / length : 1e9;
    };
    std::vector<WallRing> by_yield;
    for (size_t j = 0; j < n_rows; ++j) {
      for (double w : out.wall_rings[j]) by_yield.push_back({yield_of(w), j, w});
    }
    std::stable_sort(by_yield.begin(), by_yield.end(),
                     [](const WallRing& x, const WallRing& y) { return x.yield < y.yield; });
    for (const WallRing& ring : by_yield) {
      if (ring.yield >= options.wall_ring_min_yield_mm2) break;
      if (yield_of(ring.depth) >= options.wall_ring_min_yield_mm2) continue;
      sections.unmark({ring.depth, 1.0});
      auto& rings_j = out.wall_rings[ring.row];
      rings_j.erase(std::find(rings_j.begin(), rings_j.end(), ring.depth));
    }
  }

  report_design(sections, rows, options, &out);
  return out;
}

}  // namespace vitreo::planner
