#include "vitreo/planner/coverage_planner.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <functional>
#include <limits>
#include <map>
#include <stdexcept>

#include "vitreo/core/config.hpp"
#include "vitreo/core/geometry.hpp"
#include "vitreo/core/parallel.hpp"

namespace vitreo::planner {
namespace {

double k_sigma(const ProcedureConfig& p) {
  return sigma_multiplier(p.confidence, BoundSide::kOneSided);
}

// Headings of the design's sections (fewer than the layers' own).
constexpr int kProfileHeadings = 16;
constexpr double kProfileStepMm = 1.0;
constexpr double kProfileMinStepMm = 0.125;
constexpr double kProfileArcMm = 0.05;

// The outer line's angle at each of kProfileHeadings headings, as walls of the design's
// sections: rings are the outer line scaled towards c, and its angle differs between headings
// (ring_design.hpp). Depths kProfileStepMm apart, halved down to kProfileMinStepMm where linear
// interpolation would misplace the wall by more than kProfileArcMm along the shell in some
// heading (shelves of the wall, the bottom).
// `found` (if given) receives the slices; `seeds` (if given) are slices of a surface inside this
// one at some of the same depths: each of their outer ends starts the search for this one's
// (tracked outwards, instead of a scan of the whole ray).
using ProfileSlices = std::map<double, LayerBoundary>;
std::vector<MeridianWall> wall_profiles(const BoundaryFinder& finder, double top, double bottom,
                                        ProfileSlices* found = nullptr,
                                        const ProfileSlices* seeds = nullptr) {
  std::map<double, std::vector<double>> slices;  // depth -> outer angle per heading
  auto slice = [&](double z) {
    const LayerBoundary* seed = nullptr;
    if (seeds) {
      const auto it = seeds->find(z);
      if (it != seeds->end()) seed = &it->second;
    }
    LayerBoundary b = finder.layer(z, kProfileHeadings, seed);
    if (!b.centre_feasible) return false;
    std::vector<double>& alpha = slices[z];
    for (double a : b.outer_alpha) alpha.push_back(std::max(0.0, a));
    if (found) found->emplace(z, std::move(b));
    return true;
  };
  for (double z = top; z < bottom; z += kProfileStepMm) {
    if (!slice(z)) break;
  }
  slices[bottom] = std::vector<double>(kProfileHeadings, 0.0);
  // Halve a step while the middle slice departs from the line between its ends.
  std::function<void(double, double)> refine = [&](double z0, double z1) {
    if (z1 - z0 < 2.0 * kProfileMinStepMm) return;
    const double mid = 0.5 * (z0 + z1);
    if (!slice(mid)) return;
    const std::vector<double>&a0 = slices.at(z0), &a1 = slices.at(z1), &am = slices.at(mid);
    double error = 0.0;
    for (size_t k = 0; k < am.size(); ++k) {
      error = std::max(error, std::abs(am[k] - 0.5 * (a0[k] + a1[k])));
    }
    if (error * mid <= kProfileArcMm) return;
    refine(z0, mid);
    refine(mid, z1);
  };
  // A coarse step is refined where the second difference at either of its ends (8 times the
  // error at the middle, for a quadratic) says so; the step to the bottom always is.
  std::vector<double> depth;
  std::vector<const std::vector<double>*> alpha;  // map nodes stay put while slices are added
  for (const auto& entry : slices) {
    depth.push_back(entry.first);
    alpha.push_back(&entry.second);
  }
  auto bent = [&](size_t i) {
    if (i == 0 || i + 1 >= depth.size()) return false;
    for (size_t k = 0; k < alpha[i]->size(); ++k) {
      const double second = (*alpha[i + 1])[k] - 2.0 * (*alpha[i])[k] + (*alpha[i - 1])[k];
      if (std::abs(second) / 8.0 * depth[i] > kProfileArcMm) return true;
    }
    return false;
  };
  for (size_t i = 0; i + 1 < depth.size(); ++i) {
    if (bent(i) || bent(i + 1) || i + 2 == depth.size()) refine(depth[i], depth[i + 1]);
  }
  std::vector<MeridianWall> walls(kProfileHeadings);
  for (const auto& [z, alpha_by_heading] : slices) {
    for (size_t k = 0; k < walls.size(); ++k) {
      walls[k].depth_mm.push_back(z);
      walls[k].alpha_rad.push_back(alpha_by_heading[k]);
    }
  }
  return walls;
}

// The extra inflation of the lens (beyond its margin and the instrument radius) whose tangent
// cone keeps the shaft's axis `distance` from the lens spheroid. Inflating the semi-axes by m
// does not contain every point within m of an eccentric spheroid (the offset bulges past it
// between equator and pole), so this is found on the spheroid's meridian: the smallest m' with
// every point of the distance-offset inside the spheroid inflated by m'.
double lens_inflation_for(const LensConfig& lens, double base_mm, double distance_mm) {
  const double a = lens.equatorial_radius_mm, b = lens.half_thickness_mm;
  auto contains = [&](double m) {
    for (int i = 0; i <= 2000; ++i) {
      const double t = 0.5 * M_PI * i / 2000;
      const double x = a * std::cos(t), y = b * std::sin(t);
      Eigen::Vector2d n(std::cos(t) / a, std::sin(t) / b);
      n.normalize();
      const double px = x + distance_mm * n.x(), py = y + distance_mm * n.y();
      if ((px / (a + m)) * (px / (a + m)) + (py / (b + m)) * (py / (b + m)) > 1.0) return false;
    }
    return true;
  };
  double lo = distance_mm, hi = 3.0 * distance_mm + a;
  for (int k = 0; k < 60; ++k) {
    const double mid = 0.5 * (lo + hi);
    if (contains(mid))
      hi = mid;
    else
      lo = mid;
  }
  return std::max(0.0, hi - base_mm);
}

// Per heading of the design's sections (2 pi k / headings in the frame): the angles from c
// that need no cover there, inside the lens cone (first > second: none).
std::vector<std::pair<double, double>> lens_cut(const LensCone& cone, const PolarFrame& frame,
                                                size_t headings) {
  // The cone is convex: its cut of a meridian half-plane is one interval of angles (or none),
  // found by scanning and bisecting its ends, each rounded into the cone.
  auto cut_at = [&](double theta) -> std::pair<double, double> {
    auto inside = [&](double a) { return cone.blocks(frame.direction(a, theta)); };
    const double step = 0.005;
    double a = 0.0;
    while (a <= M_PI && !inside(a)) a += step;
    if (a > M_PI) return {1.0, 0.0};
    auto edge = [&](double in, double out) {
      for (int i = 0; i < 40; ++i) {
        const double mid = 0.5 * (in + out);
        (inside(mid) ? in : out) = mid;
      }
      return in;
    };
    const double first = a > 0.0 ? edge(a, a - step) : 0.0;
    while (a <= M_PI && inside(a)) a += step;
    return {first, edge(a - step, std::min(a, M_PI))};
  };
  // A section proves the cover at its own heading only; between two sections, the cover rests
  // on both. So section k may skip only what the cone holds at every heading from its
  // neighbour on one side to its neighbour on the other: a point outside the cone between two
  // sections is then required by both.
  constexpr int kSubsteps = 16;
  const double spacing = 2.0 * M_PI / static_cast<double>(headings);
  std::vector<std::pair<double, double>> cut(headings, {1.0, 0.0});
  for (size_t k = 0; k < headings; ++k) {
    const double theta = spacing * static_cast<double>(k);
    std::pair<double, double> common{0.0, M_PI};
    for (int i = -kSubsteps; i <= kSubsteps && common.first <= common.second; ++i) {
      const auto c = cut_at(theta + spacing * i / kSubsteps);
      common = {std::max(common.first, c.first), std::min(common.second, c.second)};
    }
    if (common.first <= common.second) cut[k] = common;
  }
  return cut;
}

}  // namespace

ModelGeometry::ModelGeometry(const RetinaModel& model, const ProcedureConfig& procedure,
                             double slack)
    : safe(model, k_sigma(procedure), procedure.safety_margin_mm + procedure.instrument_radius_mm),
      cover(model, 0.0, procedure.safety_margin_mm),
      slack_mm(slack) {}

namespace {

// The cone the paths keep out of: the lens inflated by the instrument radius, the planner's own
// clearance, and what keeps the shaft's axis from the spheroid between the check's samples.
LensCone path_cone_for(const SystemConfig& config) {
  const ProcedureConfig& procedure = config.procedure;
  const double base_mm = procedure.lens.margin_mm + procedure.instrument_radius_mm;
  try {
    return LensCone(procedure.lens,
                    procedure.instrument_radius_mm + config.planner.lens_clearance_mm +
                        lens_inflation_for(procedure.lens, base_mm,
                                           base_mm + 0.5 * config.supervisor.check.path_step_mm));
  } catch (const std::invalid_argument&) {
    // The procedure's own lens cone exists (the configuration checks it): this one is wider.
    throw config::Error(config.file +
                        ": planner.lens_clearance_mm: the lens inflated by it (with "
                        "procedure.lens.margin_mm and procedure.instrument_radius_mm) covers the "
                        "entry point; lower it or move procedure.lens.centre_mm away");
  }
}

}  // namespace

CoveragePlanner::CoveragePlanner(const SystemConfig& config, const RobotModel& robot)
    : config_(config),
      robot_(robot),
      cone_(config.procedure.lens, config.procedure.instrument_radius_mm),
      path_cone_(path_cone_for(config)),
      outline_(path_cone_, 256) {}

LayerPathOptions CoveragePlanner::path_options() const {
  LayerPathOptions o;
  o.step_mm = config_.planner.path_step_mm;
  o.turn_clearance_mm = config_.planner.turn_clearance_mm;
  o.lane_change_mm = config_.planner.lane_change_mm;
  o.corner_trim_mm = config_.planner.corner_trim_mm;
  return o;
}

PolarFrame CoveragePlanner::choose_frame(const SafeSurface& surface) const {
  // The deepest direction of the bound outside the lens cone: the layers' caps are centred on
  // it (for a globe through the entry point, the direction of its centre).
  const SplineGrid& g = surface.grid();
  const double lo_phi = std::max(g.phi_min_rad, robot_.limits(kPhi).lower);
  const double hi_phi = std::min(g.phi_max_rad(), robot_.limits(kPhi).upper);
  const double lo_psi = std::max(g.psi_min_rad, robot_.limits(kPsi).lower);
  const double hi_psi = std::min(g.psi_max_rad(), robot_.limits(kPsi).upper);
  double best = -1.0;
  Eigen::Vector3d best_dir = Eigen::Vector3d::UnitZ();
  for (double phi = lo_phi; phi <= hi_phi; phi += 0.02) {
    for (double psi = lo_psi; psi <= hi_psi; psi += 0.02) {
      const Eigen::Vector3d d = direction(phi, psi);
      if (path_cone_.blocks(d)) continue;
      const double r = surface.bound_radius_mm(phi, psi);
      if (r > best) {
        best = r;
        best_dir = d;
      }
    }
  }
  return PolarFrame::about(best_dir, cone_.centre_mm());
}

void CoveragePlanner::build_geometry(const RetinaModel& model, double extra_slack_mm) {
  geometry_ = std::make_unique<ModelGeometry>(model, config_.procedure,
                                              config_.planner.boundary_slack_mm + extra_slack_mm);
  if (!have_frame_) {
    frame_ = choose_frame(geometry_->safe);
    lens_cut_ = lens_cut(cone_, frame_, kProfileHeadings);
    have_frame_ = true;
  }
  BoundaryOptions bo;
  bo.slack_mm = geometry_->slack_mm;
  bo.verify = line_check_;
  bo.threads = config_.planner.threads;
  finder_ = std::make_unique<BoundaryFinder>(geometry_->safe, robot_, frame_, bo);
  BoundaryOptions co;
  co.threads = config_.planner.threads;
  cover_finder_ = std::make_unique<BoundaryFinder>(geometry_->cover, robot_, frame_, co);
  // The deepest feasible point along c.
  const double top = config_.procedure.trocar_end_depth_mm;
  double lo = top, hi = std::max(top, geometry_->safe.bound_radius_mm(
                                          std::asin(frame_.centre.x()),
                                          std::atan2(frame_.centre.y(), frame_.centre.z())));
  if (finder_->feasibility_mm(lo * frame_.centre) < 0.0) {
    bottom_mm_ = top;
    return;
  }
  for (int i = 0; i < 50; ++i) {
    const double mid = 0.5 * (lo + hi);
    if (finder_->feasibility_mm(mid * frame_.centre) >= 0.0)
      lo = mid;
    else
      hi = mid;
  }
  bottom_mm_ = lo;
}

double CoveragePlanner::wall_feasibility_mm(const Eigen::Vector3d& p) const {
  return finder_ ? finder_->feasibility_mm(p) + geometry_->slack_mm : -1.0;
}

bool CoveragePlanner::lens_or_trocar(const Eigen::Vector3d& p) const {
  return cone_.blocks(p) || p.norm() < config_.procedure.trocar_end_depth_mm;
}

bool CoveragePlanner::tip_allowed(const Eigen::Vector3d& p, double tolerance_mm,
                                  FeasibilityChain* chain) const {
  if (!finder_ || path_cone_.blocks(p) || p.norm() < config_.procedure.trocar_end_depth_mm)
    return false;
  return chain ? chain->at_least(p, -tolerance_mm) : finder_->feasibility_mm(p) >= -tolerance_mm;
}

bool CoveragePlanner::segment_clear(const Eigen::Vector3d& a, const Eigen::Vector3d& b,
                                    double step) const {
  if (!finder_) return false;  // no model yet
  const int n = std::max(1, static_cast<int>(std::ceil((b - a).norm() / step)));
  FeasibilityChain chain(*finder_);
  for (int i = 0; i <= n; ++i) {
    if (!tip_allowed(a + (b - a) * (static_cast<double>(i) / n), join_tolerance_mm(), &chain))
      return false;
  }
  return true;
}

double CoveragePlanner::join_tolerance_mm() const {
  // Outer lines lie on F = 0 at the root-found headings and within a few um of it between them
  // (interpolation): half the boundary slack, which is on top of what the safety check needs.
  return 0.5 * config_.planner.boundary_slack_mm;
}

std::vector<Eigen::Vector3d> CoveragePlanner::l_bridge(const Eigen::Vector3d& from,
                                                       const Eigen::Vector3d& to, bool axis_first,
                                                       double step) {
  std::vector<Eigen::Vector3d> bridge;
  const Eigen::Vector3d corner = axis_first ? Eigen::Vector3d(to.norm() * from.normalized())
                                            : Eigen::Vector3d(from.norm() * to.normalized());
  auto along = [&](const Eigen::Vector3d& a, const Eigen::Vector3d& b, bool on_shell) {
    const int n = std::max(1, static_cast<int>(std::ceil((b - a).norm() / step)));
    for (int i = 1; i <= n; ++i) {
      const Eigen::Vector3d x = a + (b - a) * (static_cast<double>(i) / n);
      bridge.push_back(on_shell ? Eigen::Vector3d(a.norm() * x.normalized()) : x);
    }
  };
  along(from, corner, !axis_first);
  along(corner, to, axis_first);
  bridge.back() = to;
  return bridge;
}

std::vector<Eigen::Vector3d> CoveragePlanner::bridge_from_rest(const Eigen::Vector3d& from,
                                                               const Eigen::Vector3d& to,
                                                               double step) const {
  auto clear = [&](const std::vector<Eigen::Vector3d>& bridge) {
    Eigen::Vector3d a = from;
    for (const Eigen::Vector3d& x : bridge) {
      if (!segment_clear(a, x, step)) return false;
      a = x;
    }
    return true;
  };
  // The least wall feasibility along a bridge (the lens cone and the trocar rule it out).
  auto closest_to_wall_mm = [&](const std::vector<Eigen::Vector3d>& bridge) {
    double least = std::numeric_limits<double>::infinity();
    for (const Eigen::Vector3d& x : bridge) {
      least = std::min(least, lens_or_trocar(x) ? -std::numeric_limits<double>::infinity()
                                                : wall_feasibility_mm(x));
    }
    return least;
  };
  std::vector<Eigen::Vector3d> axis_first = l_bridge(from, to, true, step);
  if (clear(axis_first)) return axis_first;
  std::vector<Eigen::Vector3d> shell_first = l_bridge(from, to, false, step);
  // A whole run with censored scans once rested 0.16 mm beyond the margin of a bound that had
  // moved in (within the planner's slack), below a plan point 2 mm deeper: the axis led through
  // the bound itself, and every retry failed the check, where the shell kept 0.15 mm beyond
  // the margin.
  if (clear(shell_first) || closest_to_wall_mm(shell_first) > closest_to_wall_mm(axis_first)) {
    return shell_first;
  }
  return axis_first;
}

void CoveragePlanner::design_layers(int keep) {
  keep = std::clamp(keep, 0, layer_count());
  // Below kept layers the design starts where the last of them surely covers to: half a
  // design radius below its depth (midway between two rings of a staggered pattern), with its
  // first row one layer spacing below that layer.
  const double rd = config_.procedure.cleaning_radius_mm - config_.planner.design_slack_mm;
  const double kept_depth_mm =
      keep > 0 ? layers_[static_cast<size_t>(keep - 1)].spec.outer.depth_mm : 0.0;
  const double top = keep > 0 ? kept_depth_mm + 0.5 * rd : config_.procedure.trocar_end_depth_mm;
  design_bottom_mm_ = bottom_mm_;
  layers_.resize(static_cast<size_t>(keep));
  if (keep > 0 && bottom_mm_ < top + 0.5 * rd) return;  // nothing left below the kept layers
  // Wall profiles of the safe surface (where lines go) and the margin surface (what the
  // cleaning sphere must reach).
  ProfileSlices site_slices;
  const std::vector<MeridianWall> site_walls =
      wall_profiles(*finder_, top, bottom_mm_, &site_slices);
  // The margin surface's bottom along c.
  double lo = bottom_mm_, hi = bottom_mm_ + 2.0;
  for (int i = 0; i < 40; ++i) {
    const double mid = 0.5 * (lo + hi);
    if (cover_finder_->feasibility_mm(mid * frame_.centre) >= 0.0)
      lo = mid;
    else
      hi = mid;
  }
  // The margin surface lies outside the safe surface: each of its outer ends is tracked
  // outwards from the safe surface's at the same depth and heading (half the scans' cost).
  const std::vector<MeridianWall> cover_walls =
      wall_profiles(*cover_finder_, top, lo, nullptr, &site_slices);
  DesignOptions o;
  o.design_radius_mm = rd;
  o.sample_mm = config_.planner.design_sample_mm;
  o.layer_spacing_mm = config_.planner.layer_spacing_mm;
  if (keep > 0) {
    o.first_row_below_top_mm =
        std::max(o.first_row_below_top_mm, config_.planner.layer_spacing_mm - 0.5 * rd);
  }
  o.measure_line_shares = measure_line_shares_;
  if (thesis_layout_) {
    o.thesis_layout = true;
    o.layer_spacing_mm = config_.procedure.cleaning_radius_mm;
  }
  o.needless_alpha_rad = lens_cut_;
  // The rings are designed on one thread while the layers' outer lines, which depend only on
  // their depths, are found on another (each layer's rays in order then).
  const std::vector<double> rows = design_rows(top, bottom_mm_, o);
  std::vector<LayerBoundary> outer_lines(rows.size());
  parallel_for(2, config_.planner.threads, [&](int task) {
    if (task == 0) {
      design_ = design_rings(site_walls, top, bottom_mm_, o, &cover_walls);
      return;
    }
    for (size_t j = 0; j < rows.size(); ++j)
      outer_lines[j] = finder_->layer(rows[j], config_.planner.headings, nullptr);
  });

  if (design_.rows.size() != rows.size())
    throw std::logic_error("design_layers: the design's rows are not design_rows");
  for (size_t j = 0; j < design_.rows.size(); ++j) {
    const RowDesign& row = design_.rows[j];
    PlannedLayer layer;
    layer.spec.index = keep + static_cast<int>(j);
    layer.outward = layer.spec.index % 2 == 0;
    // An outward layer ends where its (inward-built) loop starts, arriving along its outer
    // line; the next, inward, layer leaves from there along the cone outline (a corner, not
    // a turn back), and complete loops keep turning the same way.
    layer.spec.cone_first = !layer.outward;
    layer.spec.loop_direction = layer.outward ? 1.0 : -1.0;
    // Sites are fractions of the outer line (the design reports them at the widest
    // heading).
    for (double a : row.site_alpha_rad) {
      if (row.wall_alpha_rad > 0.0) layer.spec.ring_fractions.push_back(a / row.wall_alpha_rad);
    }
    std::sort(layer.spec.ring_fractions.begin(), layer.spec.ring_fractions.end(),
              std::greater<double>());
    // The outer loop runs the outermost ring of the design.
    if (!row.outer_line && !layer.spec.ring_fractions.empty()) {
      layer.spec.outer_fraction = layer.spec.ring_fractions.front();
      layer.spec.ring_fractions.erase(layer.spec.ring_fractions.begin());
    }
    layer.spec.centre = row.centre_site;
    layer.boundary = std::move(outer_lines[j]);
    layer.spec.outer = ShellOutline::from_boundary(layer.boundary);
    // Wall rings of the slab above this layer belong to it (see the header).
    if (j > 0) {
      for (double w : design_.wall_rings[j - 1]) {
        ShellOutline loop;
        loop.depth_mm = w;
        layer.spec.wall_loops.push_back(loop);
      }
    }
    layers_.push_back(std::move(layer));
  }
  // Wall rings below the last layer go with it.
  if (!design_.rows.empty()) {
    for (double w : design_.wall_rings.back()) {
      ShellOutline loop;
      loop.depth_mm = w;
      layers_.back().spec.wall_loops.push_back(loop);
    }
  }
}

void CoveragePlanner::build_layers_from(int first) {
  find_boundaries(first, layer_count(), false);
  build_lines_of(first, layer_count());
}

void CoveragePlanner::find_boundaries(int first, int end, bool outer_lines,
                                      const std::vector<std::vector<char>>* only) {
  // Every boundary's rays on the threads together: a deep layer carries up to 20 wall loops
  // (censored runs), and one boundary alone can take most of the time.
  struct Task {
    PlannedLayer* layer;
    int wall;  // -1: the layer's outer line
  };
  std::vector<Task> tasks;
  for (int l = first; l < end; ++l) {
    PlannedLayer& layer = layers_[static_cast<size_t>(l)];
    if (outer_lines) tasks.push_back({&layer, -1});
    for (size_t k = 0; k < layer.spec.wall_loops.size(); ++k) {
      if (only && !(*only)[static_cast<size_t>(l - first)][k]) continue;
      tasks.push_back({&layer, static_cast<int>(k)});
    }
  }
  // Each tracks its previous boundary on the newest model, read while the others are found.
  std::vector<BoundaryFinder::LayerRequest> requests;
  for (const Task& task : tasks) {
    const PlannedLayer& layer = *task.layer;
    const size_t k = static_cast<size_t>(task.wall);
    const LayerBoundary* previous = task.wall < 0 ? &layer.boundary
                                    : k < layer.walls.size() && !layer.walls[k].headings.empty()
                                        ? &layer.walls[k]
                                        : nullptr;
    const double depth_mm =
        task.wall < 0 ? layer.spec.outer.depth_mm : layer.spec.wall_loops[k].depth_mm;
    requests.push_back({depth_mm, previous});
  }
  std::vector<LayerBoundary> found = finder_->layers(requests, config_.planner.headings);
  for (int l = first; l < end; ++l) {
    PlannedLayer& layer = layers_[static_cast<size_t>(l)];
    layer.walls.resize(layer.spec.wall_loops.size());
  }
  for (size_t i = 0; i < tasks.size(); ++i) {
    PlannedLayer& layer = *tasks[i].layer;
    if (tasks[i].wall < 0) {
      layer.boundary = std::move(found[i]);
      layer.spec.outer = ShellOutline::from_boundary(layer.boundary);
      continue;
    }
    const size_t k = static_cast<size_t>(tasks[i].wall);
    layer.walls[k] = std::move(found[i]);
    layer.spec.wall_loops[k] = ShellOutline::from_boundary(layer.walls[k]);
  }
}

CoveragePlanner::NearPart CoveragePlanner::near_part(int first, int end, const Reach& reach) const {
  // A wall loop runs on its own shell: its points are those of the layer's path at its depth,
  // with the joins to the lines before and after it (off every line's shell). Their place on
  // the path the layer had before (the joins move a little between models) is widened by a
  // margin for that move and for the smoothing next to the loop.
  constexpr double kMarginMm = 15.0;
  constexpr double kOnShellMm = 1e-6;
  const auto count = static_cast<size_t>(std::max(0, end - first));
  NearPart near;
  near.first = first;
  near.find_now.resize(count);
  near.left.resize(count);
  near.repair_mm.assign(count, {0.0, std::numeric_limits<double>::infinity()});
  double offset_mm = 0.0;  // where the layer starts along the reach (the joins left out: more)
  for (size_t j = 0; j < count; ++j) {
    const PlannedLayer& layer = layers_[static_cast<size_t>(first) + j];
    const size_t loops = layer.spec.wall_loops.size();
    near.find_now[j].assign(loops, 1);
    near.left[j].assign(loops, 0);
    const TipPath& path = layer.rounded;
    // Behind the robot nothing is repaired (nor ever published again).
    const double behind_mm = reach.from_mm - offset_mm - kMarginMm;
    near.repair_mm[j].first = behind_mm;
    std::vector<double> shells{layer.spec.outer.depth_mm};
    for (const ShellOutline& loop : layer.spec.wall_loops) shells.push_back(loop.depth_mm);
    auto on_shell = [&](size_t i, double depth) {
      return std::abs(path[i].p.norm() - depth) <= kOnShellMm;
    };
    auto on_other_shell = [&](size_t i, double depth) {
      for (double d : shells)
        if (d != depth && on_shell(i, d)) return true;
      return false;
    };
    // Each loop's stretch [first, last] of arc length, NaN where it is not on the path.
    const double nan = std::numeric_limits<double>::quiet_NaN();
    std::vector<std::pair<double, double>> stretch(loops, {nan, nan});
    std::vector<char> known(loops, 0);
    for (size_t k = 0; k < loops; ++k) {
      const double depth = layer.spec.wall_loops[k].depth_mm;
      known[k] = k < layer.walls.size() && !layer.walls[k].headings.empty() &&
                 layer.walls[k].depth_mm == depth;
      if (!known[k]) continue;  // nothing to keep: found now
      size_t begin = path.size(), last = 0;
      for (size_t i = 0; i < path.size(); ++i) {
        if (!on_shell(i, depth)) continue;
        begin = std::min(begin, i);
        last = i;
      }
      if (begin == path.size()) continue;  // none (an empty path too)
      while (begin > 0 && !on_other_shell(begin - 1, depth)) --begin;
      while (last + 1 < path.size() && !on_other_shell(last + 1, depth)) ++last;
      stretch[k] = {path.arc_mm(begin), path.arc_mm(last)};
    }
    for (size_t k = 0; k < loops; ++k) {
      if (!known[k]) continue;
      const bool on_path = !std::isnan(stretch[k].first);
      auto [first_mm, last_mm] = stretch[k];
      if (!on_path) {
        // Not on the path (its centre was not feasible). Were it found on it, it would lie
        // where the next loop on the path begins (the path runs the loops in order, or in
        // reverse on an outward layer), or after the last loop (inwards: the outer loop
        // follows) or at the path's end (outwards).
        double place_mm = layer.outward ? path.length_mm() : 0.0;
        if (!layer.outward) {
          for (const auto& [a, b] : stretch)
            if (!std::isnan(b)) place_mm = std::max(place_mm, b);
        }
        for (size_t m = 0; m < loops; ++m) {
          const size_t next = layer.outward ? k - 1 - m : k + 1 + m;
          if (next >= loops) break;  // (unsigned: below 0 too)
          if (std::isnan(stretch[next].first)) continue;
          place_mm = stretch[next].first;
          break;
        }
        first_mm = last_mm = place_mm;
      }
      // A layer with no path (islands only, left to the tour) has none of its loops on it.
      const bool no_path = !on_path && path.size() < 2;
      if (!no_path && last_mm < behind_mm) {
        near.find_now[j][k] = 0;  // passed: kept as it is
      } else if (no_path || first_mm + offset_mm > reach.to_mm + kMarginMm) {
        // Beyond the reach: for the refresh, which repairs from the robot on.
        near.find_now[j][k] = 0;
        near.left[j][k] = 1;
        if (on_path) near.repair_mm[j].second = std::min(near.repair_mm[j].second, first_mm);
      }
    }
    offset_mm += path.length_mm();
  }
  return near;
}

void CoveragePlanner::build_lines_of(int first, int end,
                                     const std::vector<std::pair<double, double>>* repair_mm) {
  // Three steps, each on the threads: every layer's lines from its own boundaries with its bad
  // joins replaced (layer by layer: the layers share only what is read), the pushes and their
  // relaxation (in chunks of every layer's points: the layer being cleared, which a re-plan
  // often builds alone, can carry nine wall loops and most of the joins), the corners rounded.
  if (end <= first) return;
  const auto count = static_cast<size_t>(end - first);
  auto layer = [&](size_t k) -> PlannedLayer& { return layers_[static_cast<size_t>(first) + k]; };
  std::vector<std::vector<char>> known_clear(count);
  parallel_for(static_cast<int>(count), config_.planner.threads, [&](int k) {
    const auto kk = static_cast<size_t>(k);
    layer(kk).path = lay_lines(layer(kk));
    known_clear[kk] = replace_bad_joins(&layer(kk).path);
  });
  // The points each layer repairs: those within its window of arc length, if it has one.
  std::vector<TipPath*> paths;
  std::vector<std::pair<size_t, size_t>> repaired;
  for (size_t k = 0; k < count; ++k) {
    const TipPath& path = layer(k).path;
    paths.push_back(&layer(k).path);
    size_t begin = 0, end_point = path.size();
    if (repair_mm) {
      const auto [from_mm, to_mm] = (*repair_mm)[k];
      while (begin < end_point && path.arc_mm(begin) < from_mm) ++begin;
      while (end_point > begin && path.arc_mm(end_point - 1) >= to_mm) --end_point;
    }
    repaired.push_back({begin, end_point});
  }
  pushed_points_ += push_inside(paths, known_clear, repaired);
  parallel_for(static_cast<int>(count), config_.planner.threads, [&](int k) {
    PlannedLayer& l = layer(static_cast<size_t>(k));
    l.rounded = l.path;
    if (l.rounded.size() == 0) return;
    const auto [begin, end_point] = repaired[static_cast<size_t>(k)];
    if (begin == 0 && end_point == l.rounded.size()) {
      round_allowed_corners(&l.rounded);
      return;
    }
    std::vector<char> only(l.rounded.size(), 0);
    std::fill(only.begin() + static_cast<std::ptrdiff_t>(begin),
              only.begin() + static_cast<std::ptrdiff_t>(end_point), 1);
    round_allowed_corners(&l.rounded, &only);
  });
}

TipPath CoveragePlanner::lay_lines(const PlannedLayer& layer) const {
  if (!layer.boundary.centre_feasible) return {};  // islands only: left to the tour
  // Wall loops whose own centre is not feasible are dropped for this build.
  LayerSpec spec = layer.spec;
  spec.wall_loops.clear();
  for (size_t k = 0; k < layer.walls.size(); ++k) {
    if (layer.walls[k].centre_feasible) spec.wall_loops.push_back(layer.spec.wall_loops[k]);
  }
  return build_layer_path(frame_, path_cone_, outline_, spec, !layer.outward, path_options());
}

void CoveragePlanner::rebuild_layers(int first, int end) {
  find_boundaries(first, end, true);
  build_lines_of(first, end);
}

void CoveragePlanner::round_allowed_corners(TipPath* path, const std::vector<char>* only) const {
  // The timing stops at every sharp vertex (repaired joins meet their lines at 20-35 degrees):
  // rounded, the tip slows there instead. An arc's points lie within 0.02 mm of each other.
  if (!finder_) return;  // no model yet
  FeasibilityChain chain(*finder_);
  round_corners(
      path, CornerRounding{},
      [&](const Eigen::Vector3d& x) { return tip_allowed(x, join_tolerance_mm(), &chain); }, only);
}

std::vector<char> CoveragePlanner::replace_bad_joins(TipPath* path) const {
  // A join that leaves the safe part (a U-turn bulging past a small cap's wall) is replaced by
  // the great circle between its ends on their shell, where that is clear.
  // Join points found clear here (outside the cone and inside the wall) need no second test
  // (push_inside): most joins are clear, and each test is a global closest-point query.
  std::vector<char> known_clear;
  {
    TipPath rebuilt;
    const auto& pts = path->points();
    size_t i = 0;
    while (i < pts.size()) {
      if (pts[i].kind == PathKind::kLine || i == 0) {
        rebuilt.append(pts[i].p, pts[i].layer, pts[i].kind);
        known_clear.push_back(0);
        ++i;
        continue;
      }
      size_t j = i;
      bool bad = false;
      FeasibilityChain chain(*finder_);
      while (j < pts.size() && pts[j].kind != PathKind::kLine) {
        bad = bad || path_cone_.blocks(pts[j].p) || !chain.at_least(pts[j].p, 0.0);
        ++j;
      }
      if (bad && j < pts.size()) {
        const Eigen::Vector3d a = pts[i - 1].p, b = pts[j].p;
        const double depth = 0.5 * (a.norm() + b.norm());
        const Eigen::Vector3d ua = a.normalized(), ub = b.normalized();
        const double angle = std::acos(std::clamp(ua.dot(ub), -1.0, 1.0));
        const int m =
            std::max(1, static_cast<int>(std::ceil(depth * angle / config_.planner.path_step_mm)));
        std::vector<Eigen::Vector3d> arc;
        bool clear = true;
        for (int k = 1; k < m; ++k) {
          const double t = static_cast<double>(k) / m;
          const Eigen::Vector3d d =
              angle > 1e-12
                  ? Eigen::Vector3d((std::sin((1 - t) * angle) * ua + std::sin(t * angle) * ub) /
                                    std::sin(angle))
                  : ua;
          const Eigen::Vector3d x = ((1 - t) * a.norm() + t * b.norm()) * d;
          clear = clear && !path_cone_.blocks(x) && chain.at_least(x, 0.0);
          arc.push_back(x);
        }
        if (clear) {
          for (const Eigen::Vector3d& x : arc) {
            rebuilt.append(x, pts[i].layer, PathKind::kConnector);
            known_clear.push_back(1);
          }
          i = j;
          continue;
        }
      }
      for (size_t k = i; k < j; ++k) {
        rebuilt.append(pts[k].p, pts[k].layer, pts[k].kind);
        known_clear.push_back(bad ? 0 : 1);
      }
      i = j;
    }
    *path = std::move(rebuilt);
  }
  return known_clear;
}

int CoveragePlanner::push_inside(const std::vector<TipPath*>& paths,
                                 const std::vector<std::vector<char>>& known_clear,
                                 const std::vector<std::pair<size_t, size_t>>& repaired) const {
  // Joins can graze what the lines avoid: push such points off the lens cone (away from the
  // lens centre's direction) and back inside the wall (towards c), on their own shell. Each
  // point on its own, so in small chunks of every path on the planner's threads: the queries
  // crowd about the few joins that move.
  constexpr size_t kChunk = 8;
  std::vector<std::pair<size_t, size_t>> chunks;  // (path, first point)
  auto chunks_of = [&](const std::vector<char>& paths_taken) {
    chunks.clear();
    for (size_t k = 0; k < paths.size(); ++k) {
      if (!paths_taken[k]) continue;
      for (size_t first = repaired[k].first; first < repaired[k].second; first += kChunk)
        chunks.push_back({k, first});
    }
  };
  auto for_chunks = [&](const auto& body) {
    parallel_for(static_cast<int>(chunks.size()), config_.planner.threads, [&](int c) {
      const auto [k, first] = chunks[static_cast<size_t>(c)];
      for (size_t i = first; i < std::min(repaired[k].second, first + kChunk); ++i) body(k, i);
    });
  };
  const Eigen::Vector3d lens = cone_.centre_mm().normalized();
  // Per path: its points as pushed (then relaxed), and per point whether the push moved it,
  // whether it lies near a move, and whether it moved in the relaxation's round before / this one.
  struct Work {
    std::vector<Eigen::Vector3d> pts;
    std::vector<char> pushed, near, moved_before, moved_now;
  };
  std::vector<Work> work(paths.size());
  for (size_t k = 0; k < paths.size(); ++k) {
    work[k].pts.resize(paths[k]->size());
    for (size_t i = 0; i < paths[k]->size(); ++i) work[k].pts[i] = (*paths[k])[i].p;
    work[k].pushed.assign(paths[k]->size(), 0);
  }
  chunks_of(std::vector<char>(paths.size(), 1));
  for_chunks([&](size_t k, size_t i) {
    const TipPath& path = *paths[k];
    Eigen::Vector3d p = path[i].p;
    const double depth = p.norm();
    bool changed = false;
    if (path_cone_.blocks(p)) {
      Eigen::Vector3d u = p / depth;
      Eigen::Vector3d away = u - u.dot(lens) * lens;
      if (away.norm() < 1e-9) away = lens.unitOrthogonal();
      away.normalize();
      // Rotate u away from the lens direction in the plane (lens, away) until it is clear.
      const double a0 = std::acos(std::clamp(u.dot(lens), -1.0, 1.0));
      double lo = a0, hi = a0 + 1.0;
      for (int it = 0; it < 40; ++it) {
        const double mid = 0.5 * (lo + hi);
        if (path_cone_.blocks(std::cos(mid) * lens + std::sin(mid) * away))
          lo = mid;
        else
          hi = mid;
      }
      p = depth * (std::cos(hi) * lens + std::sin(hi) * away);
      changed = true;
    }
    // Lines lie inside their layer's outer line by construction (the feasible part of each ray
    // starts at c): only the joins between them need the wall test.
    if (path[i].kind != PathKind::kLine && !known_clear[k][i] && finder_->feasibility_mm(p) < 0.0) {
      double alpha, theta;
      frame_.to_polar(p, &alpha, &theta);
      double lo = 0.0, hi = alpha;  // feasible at lo (the centre), not at hi
      if (finder_->feasibility_at(depth, 0.0, theta) >= 0.0) {
        for (int it = 0; it < 40; ++it) {
          const double mid = 0.5 * (lo + hi);
          if (finder_->feasibility_at(depth, mid, theta) >= 0.0)
            lo = mid;
          else
            hi = mid;
        }
        p = depth * frame_.direction(lo, theta);
        changed = true;
      }
    }
    work[k].pts[i] = p;
    work[k].pushed[i] = changed ? 1 : 0;
  });
  // Moved points leave kinks: relax the neighbourhoods of the moves (moving averages on the
  // shell of each point), keeping every relaxed point clear, a few rounds.
  int moved_count = 0;
  std::vector<char> to_relax(paths.size(), 0);
  for (size_t k = 0; k < paths.size(); ++k) {
    Work& w = work[k];
    const size_t n = w.pts.size();
    const int m = static_cast<int>(std::count(w.pushed.begin(), w.pushed.end(), 1));
    moved_count += m;
    if (m == 0) continue;
    to_relax[k] = 1;
    w.near.assign(n, 0);
    for (size_t i = 0; i < n; ++i) {
      if ((w.pts[i] - (*paths[k])[i].p).norm() > 1e-9) {
        for (size_t j = i >= 6 ? i - 6 : 0; j < std::min(n, i + 7); ++j) w.near[j] = 1;
      }
    }
    w.moved_before.assign(n, 1);
    w.moved_now.assign(n, 0);
  }
  chunks_of(to_relax);
  for (int round = 0; round < 8 && !chunks.empty(); ++round) {
    std::vector<std::vector<Eigen::Vector3d>> next(paths.size());
    for (size_t k = 0; k < paths.size(); ++k) {
      if (!to_relax[k]) continue;
      next[k] = work[k].pts;
      std::fill(work[k].moved_now.begin(), work[k].moved_now.end(), 0);
    }
    // A point none of whose three points moved in the round before gets the same average as
    // then, and the same verdict: it is not tested again (the same result, fewer queries).
    for_chunks([&](size_t k, size_t i) {
      Work& w = work[k];
      const std::vector<Eigen::Vector3d>& pts = w.pts;
      if (i == 0 || i + 1 >= pts.size() || !w.near[i]) return;
      if (!w.moved_before[i - 1] && !w.moved_before[i] && !w.moved_before[i + 1]) return;
      const Eigen::Vector3d avg = 0.25 * pts[i - 1] + 0.5 * pts[i] + 0.25 * pts[i + 1];
      const Eigen::Vector3d x = pts[i].norm() * avg.normalized();
      if (!path_cone_.blocks(x) && finder_->feasibility_mm(x) >= 0.0) {
        next[k][i] = x;
        w.moved_now[i] = x != pts[i] ? 1 : 0;
      }
    });
    for (size_t k = 0; k < paths.size(); ++k) {
      if (!to_relax[k]) continue;
      work[k].pts = std::move(next[k]);
      work[k].moved_before.swap(work[k].moved_now);
    }
  }
  for (size_t k = 0; k < paths.size(); ++k) {
    TipPath out;
    for (size_t i = 0; i < paths[k]->size(); ++i)
      out.append(work[k].pts[i], (*paths[k])[i].layer, (*paths[k])[i].kind);
    *paths[k] = std::move(out);
  }
  return moved_count;
}

void CoveragePlanner::plan(const RetinaModel& model, double extra_slack_mm) {
  const auto start = std::chrono::steady_clock::now();  // for the report only
  build_geometry(model, extra_slack_mm);
  design_layers(0);
  build_layers_from(0);
  refresh_cursor_ = 0;
  refresh_from_ = -1;
  last_plan_ms_ =
      std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
}

void CoveragePlanner::replan(const RetinaModel& model, int current, double extra_slack_mm) {
  replan_near(model, current, extra_slack_mm);
  const double near_ms = last_plan_ms_;
  refresh_later();
  last_plan_ms_ += near_ms;
}

void CoveragePlanner::replan_near(const RetinaModel& model, int current, double extra_slack_mm,
                                  bool current_only, Reach reach) {
  const auto start = std::chrono::steady_clock::now();  // for the report only
  // A refresh still pending from the model before is dropped: the layers it would refresh
  // come round again, and the bottom's move is measured again on this model.
  build_geometry(model, extra_slack_mm);
  const int n = layer_count();
  current = std::clamp(current, 0, std::max(0, n - 1));
  const int near_end = std::min(n, current + config_.planner.near_layers);
  const int built_end = current_only ? std::min(near_end, current + 1) : near_end;
  left_ = near_part(current, built_end, reach);
  find_boundaries(current, built_end, true, &left_.find_now);
  build_lines_of(current, built_end, &left_.repair_mm);
  refresh_from_ = built_end;
  refresh_near_end_ = near_end;
  last_plan_ms_ =
      std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
}

void CoveragePlanner::refresh_later() {
  if (refresh_from_ < 0) return;
  const auto start = std::chrono::steady_clock::now();  // for the report only
  const int near_end = refresh_near_end_;
  // The wall loops the re-plan left beyond its trajectory's reach (their layers repaired from
  // the robot on), then the next layer if it waited.
  const bool any_left = std::any_of(left_.left.begin(), left_.left.end(), [](const auto& v) {
    return std::find(v.begin(), v.end(), 1) != v.end();
  });
  if (any_left) {
    const int left_end = left_.first + static_cast<int>(left_.left.size());
    for (auto& window : left_.repair_mm) window.second = std::numeric_limits<double>::infinity();
    find_boundaries(left_.first, left_end, false, &left_.left);
    build_lines_of(left_.first, left_end, &left_.repair_mm);
  }
  left_ = NearPart();
  rebuild_layers(refresh_from_, near_end);
  refresh_from_ = -1;
  const int n = layer_count();
  // Readings moved the bottom (typically out, as the band narrows from the prior's): the
  // layers after the near ones were designed for another depth range. Design them afresh.
  if (std::abs(bottom_mm_ - design_bottom_mm_) > config_.planner.redesign_depth_change_mm) {
    design_layers(near_end);
    build_layers_from(near_end);
    refresh_cursor_ = 0;
    ++redesigns_;
  } else {
    const int far = n - near_end;
    for (int k = 0; k < std::min(far, config_.planner.refresh_layers_per_model); ++k) {
      const int l = near_end + (refresh_cursor_++ % far);
      rebuild_layers(l, l + 1);
    }
  }
  last_plan_ms_ =
      std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
}

TipPath CoveragePlanner::join(const TipPath& a, const TipPath& b, int layer) const {
  TipPath out;
  if (a.size() < 2 || b.size() < 2) return out;
  const Eigen::Vector3d p = a.back(), q = b[0].p;
  const Eigen::Vector3d tp = (a.back() - a[a.size() - 2].p).normalized();
  const Eigen::Vector3d tq = (b[1].p - b[0].p).normalized();
  const double step = config_.planner.path_step_mm;
  // A smooth join if it is clear, else the straight segment, else through the centre line.
  const std::vector<Eigen::Vector3d> smooth = hermite_connector(p, tp, q, tq, 0.5, step);
  bool smooth_ok = true;
  Eigen::Vector3d prev = p;
  for (const Eigen::Vector3d& x : smooth) {
    smooth_ok = smooth_ok && segment_clear(prev, x, step);
    prev = x;
  }
  smooth_ok = smooth_ok && segment_clear(prev, q, step);
  out.append(p, layer, PathKind::kTransfer);
  if (smooth_ok) {
    for (const Eigen::Vector3d& x : smooth) out.append(x, layer, PathKind::kTransfer);
  } else if (segment_clear(p, q, step)) {
    const int m = std::max(1, static_cast<int>(std::ceil((q - p).norm() / step)));
    for (int i = 1; i < m; ++i)
      out.append(p + (q - p) * (static_cast<double>(i) / m), layer, PathKind::kTransfer);
  } else if (const std::optional<Eigen::Vector3d> via = clear_via(p, q, step)) {
    // Two straight pieces through a point pushed off the lens cone and the wall.
    for (const auto& [from, to] : {std::make_pair(p, *via), std::make_pair(*via, q)}) {
      const int m = std::max(1, static_cast<int>(std::ceil((to - from).norm() / step)));
      for (int i = 1; i <= m; ++i)
        out.append(from + (to - from) * (static_cast<double>(i) / m), layer, PathKind::kTransfer);
    }
  } else {
    // Along p's shell to the centre line, along it, and out along q's shell (great circles on
    // the shells: never shallower than either point).
    auto on_shell = [&](const Eigen::Vector3d& from, const Eigen::Vector3d& to) {
      const double depth = from.norm();
      const Eigen::Vector3d a = from / depth, b = to.normalized();
      const double angle = std::acos(std::clamp(a.dot(b), -1.0, 1.0));
      const int m = std::max(1, static_cast<int>(std::ceil(depth * angle / step)));
      for (int i = 1; i <= m; ++i) {
        const double t = static_cast<double>(i) / m;
        const Eigen::Vector3d d =
            angle > 1e-12
                ? Eigen::Vector3d((std::sin((1 - t) * angle) * a + std::sin(t * angle) * b) /
                                  std::sin(angle))
                : a;
        out.append(depth * d, layer, PathKind::kTransfer);
      }
    };
    on_shell(p, frame_.centre);
    const Eigen::Vector3d c0 = p.norm() * frame_.centre, c1 = q.norm() * frame_.centre;
    const int m = std::max(1, static_cast<int>(std::ceil((c1 - c0).norm() / step)));
    for (int i = 1; i <= m; ++i)
      out.append(c0 + (c1 - c0) * (static_cast<double>(i) / m), layer, PathKind::kTransfer);
    on_shell(c1, q);
  }
  out.append(q, layer, PathKind::kTransfer);
  return out;
}

std::optional<Eigen::Vector3d> CoveragePlanner::clear_via(const Eigen::Vector3d& p,
                                                          const Eigen::Vector3d& q,
                                                          double step) const {
  // Candidates: the midpoint moved away from the lens's direction and towards the axis c, by
  // growing amounts.
  const Eigen::Vector3d mid = 0.5 * (p + q);
  const Eigen::Vector3d lens = cone_.centre_mm().normalized();
  Eigen::Vector3d away = mid.normalized() - lens;
  away -= away.dot(mid.normalized()) * mid.normalized();
  if (away.norm() < 1e-9) away = mid.normalized().unitOrthogonal();
  away.normalize();
  Eigen::Vector3d inward = mid.norm() * frame_.centre - mid;
  if (inward.norm() > 1e-9) inward.normalize();
  for (double amount : {0.2, 0.4, 0.7, 1.0, 1.5}) {
    for (const Eigen::Vector3d& dir :
         {away, Eigen::Vector3d((away + inward).normalized()), inward}) {
      const Eigen::Vector3d via = mid + amount * dir;
      if (segment_clear(p, via, step) && segment_clear(via, q, step)) return via;
    }
  }
  return std::nullopt;
}

TipPath CoveragePlanner::path_from(int first) const {
  // The layers come rounded (build_layer); what is left to round is where they meet their
  // joins: the joins' points and the layers' ends.
  TipPath out;
  std::vector<char> meets;  // per point of out
  // The path starts with the transfer into `first` from the last layer before it that has a
  // path: a robot on that transfer is on the path (without it, the robot's nearest point was
  // a line anywhere near the transfer, once 115 mm along the layer).
  const TipPath* before = nullptr;
  for (int l = std::min(first, layer_count()) - 1; l >= 0 && !before; --l) {
    if (layers_[static_cast<size_t>(l)].rounded.size() >= 2) {
      before = &layers_[static_cast<size_t>(l)].rounded;
    }
  }
  for (int l = std::max(0, first); l < layer_count(); ++l) {
    const TipPath& p = layers_[static_cast<size_t>(l)].rounded;
    if (p.size() < 2) continue;
    if (out.size() >= 2 || before) {
      out.append(join(out.size() >= 2 ? out : *before, p, l));
      meets.resize(out.size(), 1);
      before = nullptr;
    }
    if (!meets.empty()) meets.back() = 1;
    const size_t start = out.size();
    out.append(p);
    meets.resize(out.size(), 0);
    if (start < out.size()) meets[start] = 1;
    meets.back() = 1;
  }
  round_allowed_corners(&out, &meets);
  return out;
}

}  // namespace vitreo::planner
