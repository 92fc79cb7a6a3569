#include "vitreo/planner/local_search.hpp"

#include <array>
#include <cassert>
#include <stdexcept>

namespace vitreo::tsp {

LocalSearch::LocalSearch(const CostMatrix& cost, const NeighbourLists& neighbours,
                         LocalSearchOptions options)
    : cost_(cost), neighbours_(neighbours), options_(options), n_(cost.size()) {
  if (neighbours.size() != n_) {
    throw std::invalid_argument("LocalSearch: neighbour lists are for another matrix size");
  }
  if (options_.max_segment < 1 || options_.max_segment > kMaxSegment) {
    throw std::invalid_argument("LocalSearch: max_segment must be in 1 .. 8");
  }
  // Acceptance threshold relative to the instance's scale (see the header).
  double nearest_sum = 0.0;
  if (neighbours.k() > 0) {
    for (int i = 0; i < n_; ++i) nearest_sum += cost_(i, neighbours.of(i)[0]);
  }
  min_gain_ = n_ > 0 ? 1e-12 * nearest_sum / n_ : 0.0;
  tour_.resize(static_cast<size_t>(n_));
  pos_.resize(static_cast<size_t>(n_));
  queue_.resize(static_cast<size_t>(n_));
  queued_.assign(static_cast<size_t>(n_), 0);
}

void LocalSearch::fix_edge(int a, int b) {
  if (a >= 0 && (a >= n_ || b < 0 || b >= n_ || a == b)) {
    throw std::invalid_argument("LocalSearch::fix_edge: not an edge of this instance");
  }
  fixed_a_ = a < 0 ? -1 : a;
  fixed_b_ = a < 0 ? -1 : b;
}

void LocalSearch::push(int node) {
  if (queued_[static_cast<size_t>(node)]) return;
  queued_[static_cast<size_t>(node)] = 1;
  size_t tail = queue_head_ + queue_size_;
  if (tail >= queue_.size()) tail -= queue_.size();
  queue_[tail] = node;
  ++queue_size_;
}

void LocalSearch::run_queue() {
  while (queue_size_ > 0) {
    const int a = queue_[queue_head_];
    if (++queue_head_ == queue_.size()) queue_head_ = 0;
    --queue_size_;
    queued_[static_cast<size_t>(a)] = 0;
    // A move re-queues every node whose edges changed, a included.
    improve_from(a);
  }
}

double LocalSearch::improve(std::vector<int>& tour) {
  if (!is_permutation_of(tour, n_)) {
    throw std::invalid_argument("LocalSearch::improve: the tour is not a permutation of 0..n-1");
  }
  two_opt_moves_ = or_opt_moves_ = 0;
  if (n_ < 4) return 0.0;
  const double before = tour_cost(cost_, tour, true);
  for (int p = 0; p < n_; ++p) {
    tour_[static_cast<size_t>(p)] = tour[static_cast<size_t>(p)];
    pos_[static_cast<size_t>(tour[static_cast<size_t>(p)])] = p;
  }
  queue_head_ = queue_size_ = 0;
  for (int p = 0; p < n_; ++p) push(tour_[static_cast<size_t>(p)]);
  run_queue();
  while (options_.final_sweep) {
    const int64_t moves = two_opt_moves_ + or_opt_moves_;
    for (int p = 0; p < n_; ++p) push(tour_[static_cast<size_t>(p)]);
    run_queue();
    if (two_opt_moves_ + or_opt_moves_ == moves) break;
  }
  tour.assign(tour_.begin(), tour_.end());
  const double after = tour_cost(cost_, tour, true);
  return before - after;
}

bool LocalSearch::improve_from(int a) {
  if (options_.two_opt && try_two_opt(a)) return true;
  if (options_.or_opt && try_or_opt(a)) return true;
  return false;
}

bool LocalSearch::try_two_opt(int a) {
  const int k = neighbours_.k();
  const int* near = neighbours_.of(a);
  for (int side = 0; side < 2; ++side) {
    const bool forward = side == 0;
    const int b = forward ? succ(a) : pred(a);
    if (fixed(a, b)) continue;
    const double d_ab = cost_(a, b);
    for (int q = 0; q < k; ++q) {
      const int c = near[q];
      const double d_ac = cost_(a, c);
      if (d_ac >= d_ab) break;  // no gain possible from here on (lists are sorted)
      const int d = forward ? succ(c) : pred(c);
      if (c == b || d == a || fixed(c, d)) continue;
      const double d_cd = cost_(c, d), d_bd = cost_(b, d);
      if (gains(d_ab + d_cd - d_ac - d_bd, d_ab + d_cd + d_ac + d_bd)) {
        // Forward: edges a->b and c->d. Backward: b->a and d->c, the same move seen from b.
        if (forward) {
          apply_two_opt(a, c);
        } else {
          apply_two_opt(b, d);
        }
        ++two_opt_moves_;
        push(a);
        push(b);
        push(c);
        push(d);
        return true;
      }
    }
  }
  return false;
}

bool LocalSearch::try_or_opt(int a) {
  const int k = neighbours_.k();
  std::array<int, kMaxSegment> segment{};
  for (int length = 1; length <= options_.max_segment; ++length) {
    if (n_ - length < 3) break;
    // The segment starts at a (a is its first node) or ends at a.
    for (int where = 0; where < (length == 1 ? 1 : 2); ++where) {
      int f = a, l = a;
      if (where == 0) {
        for (int s = 1; s < length; ++s) l = succ(l);
      } else {
        for (int s = 1; s < length; ++s) f = pred(f);
      }
      for (int s = 0, v = f; s < length; ++s, v = succ(v)) segment[static_cast<size_t>(s)] = v;
      auto in_segment = [&segment, length](int v) {
        for (int s = 0; s < length; ++s) {
          if (segment[static_cast<size_t>(s)] == v) return true;
        }
        return false;
      };
      const int p = pred(f), nx = succ(l);
      if (fixed(p, f) || fixed(l, nx)) continue;
      const double d_pf = cost_(p, f), d_lnx = cost_(l, nx), d_pnx = cost_(p, nx);
      const double removal_gain = d_pf + d_lnx - d_pnx;
      const double removal_size = d_pf + d_lnx + d_pnx;
      if (!gains(removal_gain, removal_size)) continue;
      // Try both ends of the segment as the one that lands next to a neighbour c.
      for (int end = 0; end < (length == 1 ? 1 : 2); ++end) {
        const int x = end == 0 ? f : l;
        const int y = end == 0 ? l : f;
        const int* near = neighbours_.of(x);
        for (int q = 0; q < k; ++q) {
          const int c = near[q];
          const double d_xc = cost_(x, c);
          if (d_xc >= removal_gain) break;
          if (in_segment(c)) continue;
          // Insert between c and succ(c): c x .. y succ(c).
          const int cs = succ(c);
          if (!in_segment(cs) && !fixed(c, cs)) {
            const double d_ycs = cost_(y, cs), d_ccs = cost_(c, cs);
            if (gains(removal_gain - (d_xc + d_ycs - d_ccs), removal_size + d_xc + d_ycs + d_ccs)) {
              apply_or_opt(f, l, length, c, cs, /*reversed=*/x == l);
              return true;
            }
          }
          // Insert between pred(c) and c: pred(c) y .. x c.
          const int cp = pred(c);
          if (!in_segment(cp) && !fixed(cp, c)) {
            const double d_ycp = cost_(y, cp), d_cpc = cost_(cp, c);
            if (gains(removal_gain - (d_xc + d_ycp - d_cpc), removal_size + d_xc + d_ycp + d_cpc)) {
              apply_or_opt(f, l, length, cp, c, /*reversed=*/x == f);
              return true;
            }
          }
        }
      }
    }
  }
  return false;
}

void LocalSearch::apply_two_opt(int a, int c) {
  const int b = succ(a), d = succ(c);
  // Reverse the path b .. c, or equivalently its complement d .. a, whichever is shorter.
  int i = pos_[static_cast<size_t>(b)], j = pos_[static_cast<size_t>(c)];
  int length = j - i;
  if (length < 0) length += n_;
  ++length;
  if (2 * length > n_) {
    i = pos_[static_cast<size_t>(d)];
    j = pos_[static_cast<size_t>(a)];
    length = n_ - length;
  }
  for (int t = 0; t < length / 2; ++t) {
    const int u = tour_[static_cast<size_t>(i)], v = tour_[static_cast<size_t>(j)];
    tour_[static_cast<size_t>(i)] = v;
    pos_[static_cast<size_t>(v)] = i;
    tour_[static_cast<size_t>(j)] = u;
    pos_[static_cast<size_t>(u)] = j;
    i = next_pos(i);
    j = prev_pos(j);
  }
}

void LocalSearch::apply_or_opt(int f, int l, int length, int c0, int e0, bool reversed) {
  const int p = pred(f), nx = succ(l);
  std::array<int, kMaxSegment> moved{};
  for (int s = 0, v = f; s < length; ++s, v = succ(v)) {
    moved[static_cast<size_t>(reversed ? length - 1 - s : s)] = v;
  }
  // The cycle is S B C with S = f .. l, B = nx .. c0, C = e0 .. p; the result is B S' C.
  const int start = pos_[static_cast<size_t>(f)];
  int size_b = pos_[static_cast<size_t>(c0)] - pos_[static_cast<size_t>(nx)];
  if (size_b < 0) size_b += n_;
  ++size_b;
  int size_c = pos_[static_cast<size_t>(p)] - pos_[static_cast<size_t>(e0)];
  if (size_c < 0) size_c += n_;
  ++size_c;
  assert(size_b + size_c + length == n_);
  auto wrap = [this](int q) { return q >= n_ ? q - n_ : (q < 0 ? q + n_ : q); };
  auto place = [this](int position, int node) {
    tour_[static_cast<size_t>(position)] = node;
    pos_[static_cast<size_t>(node)] = position;
  };
  if (size_b <= size_c) {
    // Shift B back over S, then S' after it.
    for (int t = 0; t < size_b; ++t) {
      place(wrap(start + t), tour_[static_cast<size_t>(wrap(start + length + t))]);
    }
    for (int s = 0; s < length; ++s) place(wrap(start + size_b + s), moved[static_cast<size_t>(s)]);
  } else {
    // Shift C forward over S, then S' before it (c0, the end of B, precedes C cyclically).
    const int c_start = wrap(start - size_c);
    for (int t = size_c - 1; t >= 0; --t) {
      place(wrap(c_start + t + length), tour_[static_cast<size_t>(wrap(c_start + t))]);
    }
    for (int s = 0; s < length; ++s) place(wrap(c_start + s), moved[static_cast<size_t>(s)]);
  }
  ++or_opt_moves_;
  push(p);
  push(nx);
  push(c0);
  push(e0);
  push(f);
  push(l);
}

}  // namespace vitreo::tsp
