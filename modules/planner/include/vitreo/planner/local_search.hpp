#pragma once
// 2-opt and Or-opt local search for symmetric travelling-salesman tours.
//
// The tour is an array with a position index, so a 2-opt move reverses the shorter of the two
// paths it creates and an Or-opt move shifts the shorter of the two blocks beside the moved
// segment: both cost O(min(side)) and the cycle is the same whichever side moves.
//
// Moves are searched from one node at a time through its neighbour list (Bentley 1992):
//  - 2-opt from node a with tour neighbour b (successor or predecessor): for c in N(a) with
//    c(a, c) < c(a, b), d the neighbour of c on the same side, replace {a b, c d} by
//    {a c, b d} if that gains. Any improving 2-opt move has c(a, c) < c(a, b) or
//    c(b, d) < c(c, d), so it is seen from a or from d: with full neighbour lists (k = n - 1)
//    a search that finds nothing from any node is 2-opt optimal.
//  - Or-opt: a segment of 1 .. max_segment nodes starting or ending at a is cut out (gain g
//    = c(p, f) + c(l, n) - c(p, n) for the path p f .. l n) and inserted, either way round,
//    next to a neighbour c of one of its ends (c(end, c) < g), between c and either tour
//    neighbour of c.
// Don't-look bits (a FIFO queue of nodes to look at) restrict the search to nodes whose tour
// edges changed; `final_sweep` re-queues every node until a full pass finds nothing, which
// makes the result a local optimum of the neighbour-list neighbourhood.
//
// A fixed edge (fix_edge) is never removed. Open paths use it: a dummy node with zero cost to
// every node closes the path into a tour, and the edge dummy-start is fixed.
//
// Moves are accepted only when they gain more than min_gain() (a millionth of a millionth of
// the mean nearest-neighbour cost) plus a millionth of a millionth of the sum of the costs the
// gain is computed from. The second term bounds the gain's rounding error: where costs differ
// by millions (the cleanup tour's pairs without a transfer) and ties are common (checkpoints
// on a lattice), rounding alone made a move and its reverse both look like gains, and the
// search never ended. So rounding can never make a tour longer, nor the search cycle.

#include <cstdint>
#include <vector>

#include "vitreo/planner/tour_cost.hpp"

namespace vitreo::tsp {

struct LocalSearchOptions {
  bool two_opt = true;
  bool or_opt = true;
  /// Longest segment Or-opt moves (1 .. 3 in the classic Or-opt).
  int max_segment = 3;
  /// Re-queue every node until a full pass finds no move (see the header comment).
  bool final_sweep = false;
};

class LocalSearch {
 public:
  static constexpr int kMaxSegment = 8;

  /// `cost` and `neighbours` must outlive the search. Throws std::invalid_argument if the
  /// neighbour lists do not belong to the matrix or max_segment is outside 1 .. kMaxSegment.
  LocalSearch(const CostMatrix& cost, const NeighbourLists& neighbours,
              LocalSearchOptions options = {});

  /// Never remove the edge a-b (at most one fixed edge; a negative a clears it).
  void fix_edge(int a, int b);

  /// Improves the closed tour (a permutation of 0 .. n-1) in place. Returns the decrease in
  /// cost (>= 0). Buffers are kept between calls.
  double improve(std::vector<int>& tour);

  double min_gain() const { return min_gain_; }
  /// Moves applied by the last improve() call.
  int64_t two_opt_moves() const { return two_opt_moves_; }
  int64_t or_opt_moves() const { return or_opt_moves_; }

 private:
  int succ(int a) const { return tour_[next_pos(pos_[a])]; }
  int pred(int a) const { return tour_[prev_pos(pos_[a])]; }
  int next_pos(int p) const { return p + 1 == n_ ? 0 : p + 1; }
  int prev_pos(int p) const { return p == 0 ? n_ - 1 : p - 1; }
  bool fixed(int a, int b) const {
    return (a == fixed_a_ && b == fixed_b_) || (a == fixed_b_ && b == fixed_a_);
  }
  void push(int node);
  void run_queue();
  bool improve_from(int a);
  bool try_two_opt(int a);
  bool try_or_opt(int a);
  /// Replaces {a succ(a), c succ(c)} by {a c, succ(a) succ(c)}.
  void apply_two_opt(int a, int c);
  /// Moves the segment f .. l (forward) between c0 and e0 = succ(c0); `reversed` puts l next
  /// to c0.
  void apply_or_opt(int f, int l, int length, int c0, int e0, bool reversed);

  const CostMatrix& cost_;
  const NeighbourLists& neighbours_;
  LocalSearchOptions options_;
  int n_ = 0;
  int fixed_a_ = -1, fixed_b_ = -1;
  double min_gain_ = 0.0;
  /// Whether a move gains enough: `gain` computed from costs summing to `magnitude`.
  bool gains(double gain, double magnitude) const { return gain > min_gain_ + 1e-12 * magnitude; }
  std::vector<int> tour_, pos_;
  std::vector<int> queue_;
  std::vector<char> queued_;
  size_t queue_head_ = 0, queue_size_ = 0;
  int64_t two_opt_moves_ = 0, or_opt_moves_ = 0;
};

}  // namespace vitreo::tsp
