#include "grid/semantic_grid.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <iterator>
#include <map>
#include <memory>
#include <random>
#include <set>

namespace fg::grid {
namespace {

GridSpec two_layer_spec(std::int32_t side = 64, double clamp_lo = 0.12, double clamp_hi = 0.97) {
  GridSpec s;
  s.resolution_m = 0.5;
  s.side_cells = side;
  s.layer_count = 2;
  s.layers[0].name = "crop";
  s.layers[0].clamp_min_p = clamp_lo;
  s.layers[0].clamp_max_p = clamp_hi;
  s.layers[1].name = "tramline";
  s.layers[1].kind = LayerKind::kEvidence;
  return s;
}

/// Brute-force count of cells of a layer in `state`, to hold the incremental counts against.
std::int64_t count_state(const SemanticGrid& g, int layer, CellState state) {
  std::int64_t n = 0;
  for (std::int64_t j = g.window_j0(); j < g.window_j0() + g.side(); ++j) {
    for (std::int64_t i = g.window_i0(); i < g.window_i0() + g.side(); ++i) {
      n += g.state(layer, i, j) == state;
    }
  }
  return n;
}
std::int64_t count_occupied(const SemanticGrid& g, int layer) {
  return count_state(g, layer, CellState::kOccupied);
}

TEST(SemanticGrid, OneMeasurementUpdatesACellOnceWithItsMostInformativeValue) {
  SemanticGrid g(two_layer_spec());
  auto patch = std::make_unique<IsmPatch>();
  patch->reset(0);
  patch->add(3, 4, to_prob_u8(0.6));
  patch->add(3, 4, to_prob_u8(0.8));  // overlapping beam of the same scan
  patch->add(3, 4, to_prob_u8(0.3));
  patch->add(5, 5, kProbUnknown);
  const FuseResult r = g.fuse(*patch);
  EXPECT_EQ(r.applied, 2u);
  EXPECT_EQ(r.duplicates, 2u);
  const LogOddsTable t;
  EXPECT_EQ(g.log_odds(0, 3, 4), t[to_prob_u8(0.8)]);
  EXPECT_EQ(g.log_odds(0, 5, 5), 0);  // 0.5 changes nothing
  // The same entries in another order give the same result.
  SemanticGrid h(two_layer_spec());
  patch->reset(0);
  patch->add(3, 4, to_prob_u8(0.3));
  patch->add(3, 4, to_prob_u8(0.8));
  patch->add(3, 4, to_prob_u8(0.6));
  h.fuse(*patch);
  EXPECT_EQ(h.log_odds(0, 3, 4), g.log_odds(0, 3, 4));
}

TEST(SemanticGrid, DistinctCellPatchesTakeTheOnePassPathWithTheSameResult) {
  std::mt19937 rng(21);
  std::uniform_int_distribution<int> prob(1, 255);
  auto plain = std::make_unique<IsmPatch>(), distinct = std::make_unique<IsmPatch>();
  auto ev_plain = std::make_unique<IsmPatch>(), ev_distinct = std::make_unique<IsmPatch>();
  plain->reset(0);
  distinct->reset(0, true);
  ev_plain->reset(1);
  ev_distinct->reset(1, true);
  for (int j = -30; j < 30; ++j) {
    for (int i = -30; i < 30; ++i) {
      const auto q = static_cast<ProbU8>(prob(rng));
      plain->add(i, j, q);
      distinct->add(i, j, q);
      const Mass m = to_mass(q / 512.0, (255 - q) / 512.0);
      ev_plain->add(i, j, m);
      ev_distinct->add(i, j, m);
    }
  }
  distinct->add(100, 100, 250);  // outside the window: counted either way
  SemanticGrid a(two_layer_spec()), b(two_layer_spec());
  a.fuse(*plain);
  a.fuse(*ev_plain);
  const FuseResult r = b.fuse(*distinct);
  b.fuse(*ev_distinct);
  EXPECT_EQ(r.applied, 3600u);
  EXPECT_EQ(r.outside, 1u);
  for (int j = -30; j < 30; ++j) {
    for (int i = -30; i < 30; ++i) {
      ASSERT_EQ(a.log_odds(0, i, j), b.log_odds(0, i, j));
      ASSERT_EQ(a.evidence(1, i, j).m.o, b.evidence(1, i, j).m.o);
      ASSERT_EQ(a.evidence(1, i, j).k, b.evidence(1, i, j).k);
    }
  }
  EXPECT_EQ(a.occupied_cells(0), b.occupied_cells(0));
}

TEST(SemanticGrid, BayesUpdatesCommuteAcrossPatches) {
  // Wide clamps so no cell saturates: integer log-odds addition then commutes exactly.
  std::mt19937 rng(11);
  std::uniform_int_distribution<int> cell(-20, 19), prob(90, 166);
  std::vector<std::unique_ptr<IsmPatch>> patches;
  for (int p = 0; p < 12; ++p) {
    patches.push_back(std::make_unique<IsmPatch>());
    patches.back()->reset(0);
    for (int k = 0; k < 300; ++k) {
      patches.back()->add(cell(rng), cell(rng), static_cast<ProbU8>(prob(rng)));
    }
  }
  SemanticGrid a(two_layer_spec(64, 0.001, 0.999)), b(two_layer_spec(64, 0.001, 0.999));
  for (const auto& p : patches) a.fuse(*p);
  std::vector<int> order(patches.size());
  for (std::size_t k = 0; k < order.size(); ++k) order[k] = static_cast<int>(k);
  std::shuffle(order.begin(), order.end(), rng);
  for (int k : order) b.fuse(*patches[static_cast<std::size_t>(k)]);
  for (std::int64_t j = -20; j < 20; ++j) {
    for (std::int64_t i = -20; i < 20; ++i) ASSERT_EQ(a.log_odds(0, i, j), b.log_odds(0, i, j));
  }
}

TEST(SemanticGrid, ClampingHolds) {
  SemanticGrid g(two_layer_spec());
  auto patch = std::make_unique<IsmPatch>();
  const std::int16_t lo = to_log_odds(0.12), hi = to_log_odds(0.97);
  for (int n = 0; n < 50; ++n) {
    patch->reset(0);
    patch->add(1, 1, 250);
    patch->add(2, 2, 6);
    g.fuse(*patch);
    ASSERT_LE(g.log_odds(0, 1, 1), hi);
    ASSERT_GE(g.log_odds(0, 2, 2), lo);
  }
  EXPECT_EQ(g.log_odds(0, 1, 1), hi);
  EXPECT_EQ(g.log_odds(0, 2, 2), lo);
  // Clamped cells stay updatable: one strong contrary reading moves them back at once.
  patch->reset(0);
  patch->add(1, 1, 6);
  g.fuse(*patch);
  EXPECT_LT(g.log_odds(0, 1, 1), hi);
}

TEST(SemanticGrid, ScrollThenQueryEqualsQueryAtTranslatedCoordinates) {
  std::mt19937 rng(7);
  SemanticGrid g(two_layer_spec(64));
  auto patch = std::make_unique<IsmPatch>();
  std::map<std::pair<std::int64_t, std::int64_t>, std::int16_t> truth;
  std::map<std::pair<std::int64_t, std::int64_t>, EvidenceCell> truth_ev;
  std::uniform_int_distribution<int> step(-9, 9), offset(0, 63), prob(1, 255);
  double x = 0, y = 0;
  for (int round = 0; round < 150; ++round) {
    patch->reset(0);
    auto ev = std::make_unique<IsmPatch>();
    ev->reset(1);
    for (int k = 0; k < 30; ++k) {
      const std::int64_t i = g.window_i0() + offset(rng), j = g.window_j0() + offset(rng);
      patch->add(i, j, static_cast<ProbU8>(prob(rng)));
      ev->add(i, j, to_mass(0.3, 0.2));
    }
    g.fuse(*patch);
    g.fuse(*ev);
    for (std::int64_t j = g.window_j0(); j < g.window_j0() + 64; ++j) {
      for (std::int64_t i = g.window_i0(); i < g.window_i0() + 64; ++i) {
        truth[{i, j}] = g.log_odds(0, i, j);
        truth_ev[{i, j}] = g.evidence(1, i, j);
      }
    }
    x += step(rng) * 0.5;
    y += step(rng) * 0.5;
    g.recenter(x, y);
    for (std::int64_t j = g.window_j0(); j < g.window_j0() + 64; ++j) {
      for (std::int64_t i = g.window_i0(); i < g.window_i0() + 64; ++i) {
        const auto it = truth.find({i, j});
        ASSERT_EQ(g.log_odds(0, i, j), it == truth.end() ? 0 : it->second) << i << "," << j;
        const auto ite = truth_ev.find({i, j});
        ASSERT_EQ(g.evidence(1, i, j).m.o, ite == truth_ev.end() ? 0 : ite->second.m.o);
      }
    }
    for (auto it = truth.begin(); it != truth.end();) {
      it = g.contains(it->first.first, it->first.second) ? std::next(it) : truth.erase(it);
    }
    for (auto it = truth_ev.begin(); it != truth_ev.end();) {
      it = g.contains(it->first.first, it->first.second) ? std::next(it) : truth_ev.erase(it);
    }
    ASSERT_EQ(g.occupied_cells(0), count_occupied(g, 0));
    ASSERT_EQ(g.occupied_cells(1), count_occupied(g, 1));
    ASSERT_EQ(g.free_cells(0), count_state(g, 0, CellState::kFree));
    ASSERT_EQ(g.free_cells(1), count_state(g, 1, CellState::kFree));
  }
}

TEST(SemanticGrid, ScrollCostIsCellsEntering) {
  SemanticGrid g(two_layer_spec(256));
  EXPECT_EQ(g.recenter(0.1, 0.1), 0);
  EXPECT_EQ(g.recenter(0.6, 0.1), 256);                    // one column at 0.5 m
  EXPECT_EQ(g.recenter(0.6, 5.1), 10 * 256);               // ten rows
  EXPECT_EQ(g.recenter(2.6, 7.1), 256 * 256 - 252 * 252);  // diagonal: 4 + 4 cells
  EXPECT_EQ(g.recenter(5000.0, 0.1), 256 * 256);
}

class FixedPrior final : public PriorSource {
 public:
  std::int16_t prior_log_odds(std::int64_t i, std::int64_t) const override {
    return i >= 40 ? std::int16_t{2000} : std::int16_t{0};
  }
  void fold(std::int64_t i, std::int64_t j, std::int16_t log_odds) override {
    if (log_odds != 0) folded[{i, j}] = log_odds;
    ++calls;
    leavers.insert({i, j});
  }
  std::map<std::pair<std::int64_t, std::int64_t>, std::int16_t> folded;
  std::set<std::pair<std::int64_t, std::int64_t>> leavers;
  std::int64_t calls = 0;
};

TEST(SemanticGrid, LeavingCellsAreFoldedOnceBeforeTheirSlotIsReused) {
  SemanticGrid g(two_layer_spec(64));
  FixedPrior prior;
  g.set_prior(0, &prior);
  auto patch = std::make_unique<IsmPatch>();
  patch->reset(0);
  patch->add(-30, 5, 250);    // leaves when the window moves 3 cells east
  patch->add(-20, -30, 230);  // leaves when it moves 3 cells north
  patch->add(0, 0, 240);      // stays
  g.fuse(*patch);
  g.recenter(1.6, 1.6);  // 3 cells east and north (0.5 m cells)
  // Exactly the cells of the old window that are not in the new one, each once.
  EXPECT_EQ(prior.calls, 64 * 64 - 61 * 61);
  EXPECT_EQ(prior.leavers.size(), static_cast<std::size_t>(prior.calls));
  for (const auto& [i, j] : prior.leavers) {
    ASSERT_TRUE(i >= -32 && i < 32 && j >= -32 && j < 32) << i << "," << j;  // old window
    ASSERT_FALSE(g.contains(i, j)) << i << "," << j;
  }
  ASSERT_EQ(prior.folded.size(), 2u);
  EXPECT_EQ(prior.folded.at({-30, 5}), to_log_odds(0.97));  // clamped
  EXPECT_EQ(prior.folded.at({-20, -30}), LogOddsTable()[230]);
  g.recenter(5000.0, 0.0);  // a jump hands over the whole window
  EXPECT_EQ(prior.folded.count({0, 0}), 1u);
}

TEST(SemanticGrid, EnteringCellsTakeTheirPrior) {
  SemanticGrid g(two_layer_spec(64));
  FixedPrior prior;
  g.set_prior(0, &prior);
  g.recenter(10.0, 0.0);  // window i in [-12, 52): columns 32..51 entered
  EXPECT_EQ(g.log_odds(0, 45, 0), 2000);
  EXPECT_EQ(g.log_odds(0, 39, 0), 0);
  EXPECT_EQ(g.log_odds(0, 10, 0), 0);  // stayed: not re-initialised
  EXPECT_EQ(g.occupied_cells(0), count_occupied(g, 0));
  EXPECT_EQ(g.occupied_cells(0), 12 * 64);
  EXPECT_DOUBLE_EQ(g.occupied_area_m2(0), 12 * 64 * 0.25);
}

TEST(SemanticGrid, TileViewReportsOnlyChangedTiles) {
  SemanticGrid g(two_layer_spec(64));
  g.for_each_changed_tile(0, [](auto, auto, auto) {});  // start clean
  auto patch = std::make_unique<IsmPatch>();
  patch->reset(0);
  patch->add(3, 3, 250);    // tile (0, 0) occupied
  patch->add(-1, -1, 250);  // tile (-1, -1)
  patch->add(20, 20, 140);  // weak: stays unknown, tile unchanged
  g.fuse(*patch);
  std::map<std::pair<std::int64_t, std::int64_t>, CellState> seen;
  const int n = g.for_each_changed_tile(0, [&](std::int64_t ti, std::int64_t tj, CellState s) {
    seen[{ti, tj}] = s;
  });
  EXPECT_EQ(n, 2);
  EXPECT_EQ(seen.at({0, 0}), CellState::kOccupied);
  EXPECT_EQ(seen.at({-1, -1}), CellState::kOccupied);
  EXPECT_FALSE(g.tile_changed(0, 0, 0));
  EXPECT_EQ(g.for_each_changed_tile(0, [](auto, auto, auto) {}), 0);
  // A tile mostly free reads free; a conflicting evidence tile reads conflict.
  patch->reset(0);
  for (int j = 8; j < 16; ++j) {
    for (int i = 8; i < 13; ++i) patch->add(i, j, 10);
  }
  g.fuse(*patch);
  EXPECT_EQ(g.tile_state(0, 1, 1), CellState::kFree);
  auto ev = std::make_unique<IsmPatch>();
  for (int round = 0; round < 20; ++round) {  // two ISMs that keep contradicting each other
    ev->reset(1);
    ev->add(17, 17, to_mass(0.9, 0.0));
    g.fuse(*ev);
    ev->reset(1);
    ev->add(17, 17, to_mass(0.0, 0.9));
    g.fuse(*ev);
  }
  EXPECT_EQ(g.state(1, 17, 17), CellState::kConflict);
  EXPECT_EQ(g.tile_state(1, 2, 2), CellState::kConflict);
}

// A tile the window's trailing edge cuts keeps only its cells inside: when the ones that left
// held its state (a processed row at the back of a pass, a machine backing up over a tile
// boundary), the tile has changed and must be published again, or a subscriber keeps it.
TEST(SemanticGrid, ATileTheTrailingEdgeCutsIsReportedChanged) {
  for (const int dir : {+1, -1}) {
    SemanticGrid g(two_layer_spec(64));  // 0.5 m cells, window j in [-32, 32)
    auto patch = std::make_unique<IsmPatch>();
    // Occupied cells in the window's back row (j = -32 moving north, j = 31 moving south),
    // one tile row (8 cells) across, in both layers.
    const std::int64_t back = dir > 0 ? -32 : 31;
    patch->reset(0);
    for (int i = 0; i < 8; ++i) patch->add(i, back, 250);
    g.fuse(*patch);
    patch->reset(1);
    for (int i = 0; i < 8; ++i) patch->add(i, back, to_mass(0.9, 0.0));
    g.fuse(*patch);
    const std::int64_t tj = floor_div(back, kTileSide);
    ASSERT_EQ(g.tile_state(0, 0, tj), CellState::kOccupied);
    ASSERT_EQ(g.tile_state(1, 0, tj), CellState::kOccupied);
    for (int l = 0; l < 2; ++l) g.for_each_changed_tile(l, [](auto, auto, auto) {});
    // Two cells on: the back row leaves, the rest of its tile stays in the window.
    g.recenter(0.1, 0.1 + dir * 2 * 0.5);
    ASSERT_FALSE(g.contains(0, back + dir));
    ASSERT_TRUE(g.contains(0, back + 2 * dir));
    for (int l = 0; l < 2; ++l) {
      EXPECT_TRUE(g.tile_changed(l, 0, tj)) << "layer " << l << " moving " << dir;
      std::map<std::pair<std::int64_t, std::int64_t>, CellState> seen;
      g.for_each_changed_tile(l, [&](std::int64_t ti, std::int64_t t, CellState st) {
        seen[{ti, t}] = st;
      });
      ASSERT_TRUE(seen.count({0, tj})) << "layer " << l << " moving " << dir;
      EXPECT_EQ(seen.at({0, tj}), CellState::kUnknown);
    }
  }
}

/// The tile aggregate by its definition, cell by cell through state().
CellState reference_tile_state(const SemanticGrid& g, int layer, std::int64_t ti, std::int64_t tj) {
  int free = 0, counted = 0;
  bool conflict = false, occupied = false;
  for (std::int64_t j = tj * kTileSide; j < (tj + 1) * kTileSide; ++j) {
    for (std::int64_t i = ti * kTileSide; i < (ti + 1) * kTileSide; ++i) {
      if (!g.contains(i, j)) continue;
      ++counted;
      const CellState s = g.state(layer, i, j);
      occupied = occupied || s == CellState::kOccupied;
      conflict = conflict || s == CellState::kConflict;
      free += s == CellState::kFree;
    }
  }
  if (occupied) return CellState::kOccupied;
  if (conflict) return CellState::kConflict;
  return 2 * free > counted ? CellState::kFree : CellState::kUnknown;
}

TEST(SemanticGrid, TileStateEqualsItsCellByCellDefinitionAlsoAtTheWindowEdges) {
  SemanticGrid g(two_layer_spec(64));
  g.recenter(0.5 * 3 + 0.25, -0.5 * 5 + 0.25);  // window origin off the tile lattice
  ASSERT_NE(g.window_i0() % kTileSide, 0);
  ASSERT_NE(g.window_j0() % kTileSide, 0);
  std::mt19937 rng(7);
  auto patch = std::make_unique<IsmPatch>();
  std::map<CellState, int> seen[2];
  for (int round = 0; round < 40; ++round) {
    for (int layer = 0; layer < 2; ++layer) {
      patch->reset(layer);
      for (int e = 0; e < 600; ++e) {
        const std::int64_t i = g.window_i0() + static_cast<std::int64_t>(rng() % 64);
        const std::int64_t j = g.window_j0() + static_cast<std::int64_t>(rng() % 64);
        // Each tile keeps a character, so tiles of every aggregate state occur: occupied,
        // free, occupied and free in turn (conflict in the evidence layer), weak, random.
        const auto character = (floor_div(i, kTileSide) * 7 + floor_div(j, kTileSide) * 3) % 5;
        const int kind = character == 0   ? 0
                         : character == 1 ? 1
                         : character == 2 ? round % 2
                         : character == 3 ? 2
                                          : static_cast<int>(rng() % 3);
        if (layer == 0) {
          patch->add(i, j, static_cast<ProbU8>(kind == 0 ? 250 : kind == 1 ? 5 : 128));
        } else {
          patch->add(i, j, kind == 0 ? to_mass(0.9, 0.0) : to_mass(0.0, kind == 1 ? 0.9 : 0.2));
        }
      }
      g.fuse(*patch);
    }
    for (int layer = 0; layer < 2; ++layer) {
      for (std::int64_t tj = floor_div(g.window_j0(), kTileSide);
           tj <= floor_div(g.window_j0() + g.side() - 1, kTileSide); ++tj) {
        for (std::int64_t ti = floor_div(g.window_i0(), kTileSide);
             ti <= floor_div(g.window_i0() + g.side() - 1, kTileSide); ++ti) {
          const CellState want = reference_tile_state(g, layer, ti, tj);
          ASSERT_EQ(g.tile_state(layer, ti, tj), want)
              << "layer " << layer << " tile " << ti << "," << tj << " round " << round;
          ++seen[layer][want];
        }
      }
    }
  }
  for (CellState s : {CellState::kOccupied, CellState::kFree, CellState::kUnknown}) {
    EXPECT_GT(seen[0][s], 0) << static_cast<int>(s);
    EXPECT_GT(seen[1][s], 0) << static_cast<int>(s);
  }
  // A conflicting tile cut by the window edge, in a fresh grid: two ISMs keep contradicting
  // each other there.
  SemanticGrid fresh(two_layer_spec(64));
  fresh.recenter(0.5 * 3 + 0.25, -0.5 * 5 + 0.25);
  const std::int64_t ti = floor_div(fresh.window_i0(), kTileSide);
  const std::int64_t tj = floor_div(fresh.window_j0(), kTileSide);
  for (int round = 0; round < 20; ++round) {
    for (const Mass& m : {to_mass(0.9, 0.0), to_mass(0.0, 0.9)}) {
      patch->reset(1);
      for (std::int64_t j = tj * kTileSide; j < (tj + 1) * kTileSide; ++j) {
        for (std::int64_t i = ti * kTileSide; i < (ti + 1) * kTileSide; ++i) patch->add(i, j, m);
      }
      fresh.fuse(*patch);
    }
  }
  EXPECT_EQ(reference_tile_state(fresh, 1, ti, tj), CellState::kConflict);
  EXPECT_EQ(fresh.tile_state(1, ti, tj), CellState::kConflict);
}

TEST(SemanticGrid, MostLikelyLayerAndProbability) {
  GridSpec s = two_layer_spec();
  s.layer_count = 3;
  s.layers[2].name = "weed";
  SemanticGrid g(s);
  auto patch = std::make_unique<IsmPatch>();
  patch->reset(0);
  patch->add(1, 1, 200);
  g.fuse(*patch);
  patch->reset(2);
  patch->add(1, 1, 240);
  g.fuse(*patch);
  EXPECT_EQ(g.most_likely_layer(1, 1), 2);
  EXPECT_EQ(g.most_likely_layer(2, 2), -1);
  EXPECT_NEAR(g.probability(2, 1, 1), 240 / 256.0, 1e-3);
  EXPECT_DOUBLE_EQ(g.probability(1, 1, 1), 0.5);  // vacuous evidence
}

TEST(SemanticGrid, OutsideEntriesAreCountedNotWritten) {
  SemanticGrid g(two_layer_spec(64));
  auto patch = std::make_unique<IsmPatch>();
  patch->reset(0);
  patch->add(1000, 0, 250);
  const FuseResult r = g.fuse(*patch);
  EXPECT_EQ(r.outside, 1u);
  EXPECT_EQ(g.fuse_outside().value(), 1u);
  EXPECT_EQ(g.occupied_cells(0), 0);
}

TEST(GridSpec, ValidationNamesFieldAndLimit) {
  std::string e;
  GridSpec s = two_layer_spec(64);
  EXPECT_TRUE(validate(s, e)) << e;
  s.side_cells = 100;
  EXPECT_FALSE(validate(s, e));
  EXPECT_EQ(e, "grid.size_cells = 100: must be a power of two in 16 .. 1024");
  s = two_layer_spec(1024);
  s.layer_count = 8;
  for (int l = 0; l < 8; ++l) {
    s.layers[static_cast<std::size_t>(l)].name = "l" + std::to_string(l);
    s.layers[static_cast<std::size_t>(l)].kind = LayerKind::kEvidence;
  }
  EXPECT_FALSE(validate(s, e));
  EXPECT_NE(e.find("over the fixed budget"), std::string::npos) << e;
  s = two_layer_spec(64);
  s.layers[1].name = "crop";
  EXPECT_FALSE(validate(s, e));
  EXPECT_NE(e.find("must be unique"), std::string::npos);
}

// ---- spans and rows ---------------------------------------------------------------------------

std::set<std::pair<std::int64_t, std::int64_t>> changed_tiles(SemanticGrid& g, int layer) {
  std::set<std::pair<std::int64_t, std::int64_t>> tiles;
  g.for_each_changed_tile(layer, [&](std::int64_t ti, std::int64_t tj, CellState) {
    tiles.insert({ti, tj});
  });
  return tiles;
}

// The vector path against the entry path it replaces for runs: a patch of spans and rows and a
// patch of the same cells as single entries give the same cells, counts, tile flags and result,
// over random states, clipping at every window edge and storage rows that wrap.
TEST(SemanticGrid, SpansAndRowsFuseExactlyLikeTheSameCellsAsEntries) {
  std::mt19937 rng(11);
  for (const double clamp_hi : {0.97, 0.999}) {
    SemanticGrid runs(two_layer_spec(64, 0.12, clamp_hi)),
        cells(two_layer_spec(64, 0.12, clamp_hi));
    auto a = std::make_unique<IsmPatch>(), b = std::make_unique<IsmPatch>();
    std::uniform_int_distribution<int> prob(1, 255), len(0, 40), gap(0, 12), move(-40, 40);
    double x = 0.0, y = 0.0;
    for (int round = 0; round < 120; ++round) {
      x += move(rng) * 0.5;
      y += move(rng) * 0.5;
      ASSERT_EQ(runs.recenter(x, y), cells.recenter(x, y));
      for (int layer : {0, 1}) {
        a->reset(static_cast<std::uint8_t>(layer));
        b->reset(static_cast<std::uint8_t>(layer), true);
        std::vector<ProbU8> q;
        // Rows of the window and a few beyond it; runs start left of it and end right of it.
        for (std::int64_t j = runs.window_j0() - 2; j < runs.window_j0() + 66;
             j += 1 + gap(rng) % 3) {
          std::int64_t i = runs.window_i0() - 20 + gap(rng);
          while (i < runs.window_i0() + 84) {
            const int n = len(rng);
            const bool per_cell = layer == 0 && rng() % 2 == 0;
            if (per_cell) {
              q.resize(static_cast<std::size_t>(n));
              for (ProbU8& p : q) p = static_cast<ProbU8>(prob(rng));
              ASSERT_TRUE(a->add_row(i, j, static_cast<std::uint32_t>(n), q.data()));
              for (int k = 0; k < n; ++k) b->add(i + k, j, q[static_cast<std::size_t>(k)]);
            } else if (layer == 0) {
              const auto p = static_cast<ProbU8>(prob(rng));
              ASSERT_TRUE(a->add_span(i, i + n, j, p));
              for (int k = 0; k < n; ++k) b->add(i + k, j, p);
            } else {
              const Mass m = to_mass((rng() % 60) / 100.0, (rng() % 40) / 100.0);
              ASSERT_TRUE(a->add_span(i, i + n, j, m));
              for (int k = 0; k < n; ++k) b->add(i + k, j, m);
            }
            i += n;
            const int g = gap(rng);  // a single entry in the gap, as a hit between free runs
            if (g > 0) {
              const auto p = static_cast<ProbU8>(prob(rng));
              if (layer == 0) {
                a->add(i, j, p);
                b->add(i, j, p);
              } else {
                a->add(i, j, to_mass(0.5, 0.0));
                b->add(i, j, to_mass(0.5, 0.0));
              }
            }
            i += g;
          }
        }
        const FuseResult ra = runs.fuse(*a), rb = cells.fuse(*b);
        ASSERT_EQ(ra.applied, rb.applied);
        ASSERT_EQ(ra.outside, rb.outside);
        ASSERT_EQ(ra.wrong_kind, 0u);
        ASSERT_EQ(runs.occupied_cells(layer), cells.occupied_cells(layer));
        ASSERT_EQ(runs.free_cells(layer), cells.free_cells(layer));
        ASSERT_EQ(runs.occupied_cells(layer), count_occupied(runs, layer));
        ASSERT_EQ(runs.free_cells(layer), count_state(runs, layer, CellState::kFree));
        ASSERT_EQ(changed_tiles(runs, layer), changed_tiles(cells, layer)) << round;
      }
      for (std::int64_t j = runs.window_j0(); j < runs.window_j0() + 64; ++j) {
        for (std::int64_t i = runs.window_i0(); i < runs.window_i0() + 64; ++i) {
          ASSERT_EQ(runs.log_odds(0, i, j), cells.log_odds(0, i, j)) << i << "," << j;
          ASSERT_EQ(runs.evidence(1, i, j).m.o, cells.evidence(1, i, j).m.o);
          ASSERT_EQ(runs.evidence(1, i, j).m.f, cells.evidence(1, i, j).m.f);
          ASSERT_EQ(runs.evidence(1, i, j).k, cells.evidence(1, i, j).k);
        }
      }
    }
  }
}

// The span path of a log-odds layer (short spans masked per tile row, spans of 128 cells or
// more in update_run's blocks of 8 tile rows) and the loop for the entries of a distinct patch,
// against the two-pass entry path: a distinct patch of spans of 1 .. 15 cells at every start
// lane of a tile row and of 16 .. 300 cells, with hits between them, and a patch of the same
// cells as single entries give the same cells, counts, tile flags and result. The window moves
// so that world cells are negative, storage rows wrap and spans are clipped at both edges.
TEST(SemanticGrid, ShortAndLongSpansAtEveryAlignmentFuseLikeSingleEntries) {
  constexpr std::int32_t kSide = 128;
  const int lengths[] = {1,  2,  3,  4,  5,  6,  7,  8,   9,   10,  11,  12,  13,
                         14, 15, 16, 17, 63, 64, 65, 127, 128, 129, 200, 255, 300};
  std::mt19937 rng(23);
  std::uniform_int_distribution<int> prob(1, 255),
      pick(0, static_cast<int>(std::size(lengths)) - 1);
  SemanticGrid runs(two_layer_spec(kSide)), cells(two_layer_spec(kSide));
  auto a = std::make_unique<IsmPatch>(), b = std::make_unique<IsmPatch>();
  a->reserve_spans(1u << 14);
  std::set<std::pair<int, int>> short_seen;  // (start lane, length) of spans inside the window
  for (int round = 0; round < 16; ++round) {
    const double x = (round % 4) * 17.25 - 30.0, y = (round / 4) * 11.5 - 20.0;
    ASSERT_EQ(runs.recenter(x, y), cells.recenter(x, y));
    a->reset(0, true);
    b->reset(0);  // not distinct: the two-pass path, one write_log_odds per cell
    const std::int64_t i0 = runs.window_i0(), j0 = runs.window_j0();
    for (std::int64_t j = j0 - 2; j < j0 + kSide + 2; ++j) {
      std::int64_t i = i0 - 10 + static_cast<std::int64_t>(rng() % 8);
      while (i < i0 + kSide + 10) {
        const int n = lengths[pick(rng)];
        const auto p = static_cast<ProbU8>(prob(rng));
        ASSERT_TRUE(a->add_span(i, i + n, j, p));
        for (int k = 0; k < n; ++k) ASSERT_TRUE(b->add(i + k, j, p));
        if (n < 16 && j >= j0 && j < j0 + kSide && i >= i0 && i + n <= i0 + kSide) {
          short_seen.insert({static_cast<int>(i & 7), n});
        }
        i += n;
        if (rng() % 2 == 0) {  // a hit right after the span, as at the end of a beam
          const auto q = static_cast<ProbU8>(prob(rng));
          ASSERT_TRUE(a->add(i, j, q));
          ASSERT_TRUE(b->add(i, j, q));
          ++i;
        }
        i += static_cast<std::int64_t>(rng() % 3);
      }
    }
    const FuseResult ra = runs.fuse(*a), rb = cells.fuse(*b);
    ASSERT_EQ(ra.applied, rb.applied);
    ASSERT_EQ(ra.outside, rb.outside);
    ASSERT_EQ(ra.duplicates, 0u);
    ASSERT_EQ(rb.duplicates, 0u);
    ASSERT_EQ(runs.fuse_outside().value(), cells.fuse_outside().value());
    ASSERT_EQ(runs.occupied_cells(0), cells.occupied_cells(0));
    ASSERT_EQ(runs.free_cells(0), cells.free_cells(0));
    ASSERT_EQ(runs.occupied_cells(0), count_occupied(runs, 0));
    ASSERT_EQ(runs.free_cells(0), count_state(runs, 0, CellState::kFree));
    for (std::int64_t j = j0; j < j0 + kSide; ++j) {
      for (std::int64_t i = i0; i < i0 + kSide; ++i) {
        ASSERT_EQ(runs.log_odds(0, i, j), cells.log_odds(0, i, j)) << i << "," << j;
      }
    }
    ASSERT_EQ(changed_tiles(runs, 0), changed_tiles(cells, 0)) << round;
  }
  EXPECT_EQ(short_seen.size(), 8u * 15u);  // every start lane with every short length
}

TEST(SemanticGrid, RowsForAnEvidenceLayerAreRefusedAndCounted) {
  SemanticGrid g(two_layer_spec(64));
  auto patch = std::make_unique<IsmPatch>();
  patch->reset(1);
  const ProbU8 q[3] = {200, 200, 200};
  ASSERT_TRUE(patch->add_row(0, 0, 3, q));
  const FuseResult r = g.fuse(*patch);
  EXPECT_EQ(r.wrong_kind, 3u);
  EXPECT_EQ(r.applied, 0u);
  EXPECT_EQ(g.evidence(1, 0, 0).m.o, 0);
}

TEST(SemanticGrid, FullSpanAndRowTablesRefuseAndCount) {
  auto patch = std::make_unique<IsmPatch>();
  patch->reset(0);
  EXPECT_EQ(patch->span_capacity(), IsmPatch::kDefaultSpans);
  patch->reserve_spans(10000);
  for (std::uint32_t k = 0; k < 10000; ++k) ASSERT_TRUE(patch->add_span(0, 2, k, 100));
  EXPECT_FALSE(patch->add_span(0, 5, 0, 100));
  EXPECT_TRUE(patch->add_span(3, 3, 0, 100));  // empty: nothing to refuse
  EXPECT_EQ(patch->overflows(), 5u);
  std::vector<ProbU8> q(IsmPatch::kMaxRowCells, 100);
  ASSERT_TRUE(patch->add_row(0, 0, IsmPatch::kMaxRowCells, q.data()));
  EXPECT_FALSE(patch->add_row(0, 1, 1, q.data()));
  EXPECT_EQ(patch->overflows(), 6u);
  EXPECT_EQ(patch->cell_count(), 2ull * 10000 + IsmPatch::kMaxRowCells);
}

TEST(SemanticGrid, PriorsEnterClampedToTheLayerBounds) {
  class Certain final : public PriorSource {
   public:
    std::int16_t prior_log_odds(std::int64_t, std::int64_t) const override { return 30000; }
    void fold(std::int64_t, std::int64_t, std::int16_t) override {}
  } prior;
  SemanticGrid g(two_layer_spec(64));
  g.set_prior(0, &prior);
  g.recenter(3.0, 0.0);  // 6 columns enter
  EXPECT_EQ(g.log_odds(0, 37, 0), to_log_odds(0.97));
  EXPECT_EQ(g.log_odds(0, 0, 0), 0);
  EXPECT_EQ(g.occupied_cells(0), 6 * 64);
}

}  // namespace
}  // namespace fg::grid
