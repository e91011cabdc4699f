#include "io/tile_store.h"

#include <fcntl.h>
#include <sys/resource.h>
#include <sys/syscall.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>

#include "io/crc32.h"

namespace fg::io {
namespace {

constexpr char kTileMagic[4] = {'F', 'G', 'T', 'L'};
constexpr char kRunsMagic[4] = {'F', 'G', 'T', 'R'};  ///< FG_PriorTile, run-length form
constexpr char kDatumMagic[4] = {'F', 'G', 'T', 'D'};
constexpr std::uint16_t kVersion = 1;

template <typename T>
void put(std::uint8_t* p, T v) {
  std::memcpy(p, &v, sizeof v);  // little-endian targets only (x86-64, aarch64)
}
template <typename T>
T get(const std::uint8_t* p) {
  T v;
  std::memcpy(&v, p, sizeof v);
  return v;
}

const char* kind_dir(TileKind kind) { return kind == TileKind::kPrior ? "prior" : "seen"; }

/// Reads up to n bytes (short files give fewer); -errno on failure.
std::int64_t read_all(FileOps& files, int fd, std::uint8_t* buf, std::size_t n) {
  std::size_t got = 0;
  while (got < n) {
    const std::int64_t r = files.read(fd, buf + got, n - got);
    if (r < 0) return r;
    if (r == 0) break;
    got += static_cast<std::size_t>(r);
  }
  return static_cast<std::int64_t>(got);
}

int write_all(FileOps& files, int fd, const std::uint8_t* buf, std::size_t n) {
  std::size_t put_n = 0;
  while (put_n < n) {
    const std::int64_t r = files.write(fd, buf + put_n, n - put_n);
    if (r < 0) return static_cast<int>(r);
    if (r == 0) return -EIO;
    put_n += static_cast<std::size_t>(r);
  }
  return 0;
}

/// Writes `n` bytes to `path` through `tmp` (write, fsync, rename). 0 or -errno.
int write_atomic(FileOps& files, const char* tmp, const char* path, const std::uint8_t* buf,
                 std::size_t n) {
  const int fd = files.open(tmp, O_WRONLY | O_CREAT | O_TRUNC, 0644);
  if (fd < 0) return fd;
  int r = write_all(files, fd, buf, n);
  if (r == 0) r = files.fsync(fd);
  const int c = files.close(fd);
  if (r == 0) r = c;
  if (r == 0) r = files.rename(tmp, path);
  if (r != 0) files.unlink(tmp);
  return r;
}

}  // namespace

bool TileDatum::same(const TileDatum& o) const {
  return std::fabs(latitude_deg - o.latitude_deg) < 1e-8 &&
         std::fabs(longitude_deg - o.longitude_deg) < 1e-8 &&
         std::fabs(height_m - o.height_m) < 1e-3;
}

void write_tile_header(TileBuffer& b, TileEncoding encoding, TileKind kind, double resolution_m,
                       std::int32_t tx, std::int32_t ty, const TileDatum& datum,
                       std::uint32_t layer_crc, std::uint64_t sequence) {
  std::uint8_t* h = b.bytes.data();
  std::memcpy(h, kTileMagic, 4);
  put<std::uint16_t>(h + 4, kVersion);
  put<std::uint16_t>(h + 6, static_cast<std::uint16_t>(kTileHeaderBytes));
  h[8] = static_cast<std::uint8_t>(encoding);
  h[9] = static_cast<std::uint8_t>(kind);
  put<std::uint16_t>(h + 10, static_cast<std::uint16_t>(kMapTileSide));
  put<double>(h + 12, resolution_m);
  put<std::int32_t>(h + 20, tx);
  put<std::int32_t>(h + 24, ty);
  put<double>(h + 28, datum.latitude_deg);
  put<double>(h + 36, datum.longitude_deg);
  put<double>(h + 44, datum.height_m);
  put<std::uint32_t>(h + 52, layer_crc);
  put<std::uint64_t>(h + 56, sequence);
}

bool parse_tile(const std::uint8_t* h, std::size_t size, TileHeader& out) {
  if (size < kTileHeaderBytes + 4 || std::memcmp(h, kTileMagic, 4) != 0 ||
      get<std::uint16_t>(h + 4) != kVersion ||
      get<std::uint16_t>(h + 6) != static_cast<std::uint16_t>(kTileHeaderBytes) ||
      get<std::uint16_t>(h + 10) != static_cast<std::uint16_t>(kMapTileSide))
    return false;
  const auto e = static_cast<TileEncoding>(h[8]);
  if (e != TileEncoding::kLogOdds16 && e != TileEncoding::kProbability8 &&
      e != TileEncoding::kMass8)
    return false;
  if (size != tile_file_bytes(e)) return false;
  if (crc32(h, size - 4) != get<std::uint32_t>(h + size - 4)) return false;
  out.encoding = e;
  out.kind = static_cast<TileKind>(h[9]);
  out.resolution_m = get<double>(h + 12);
  out.tx = get<std::int32_t>(h + 20);
  out.ty = get<std::int32_t>(h + 24);
  out.datum = TileDatum{get<double>(h + 28), get<double>(h + 36), get<double>(h + 44)};
  out.layer_crc = get<std::uint32_t>(h + 52);
  out.sequence = get<std::uint64_t>(h + 56);
  return true;
}

std::size_t expand_tile_runs(const std::uint8_t* data, std::size_t len, std::uint8_t* out) {
  if (len < kTileHeaderBytes + 4 || std::memcmp(data, kRunsMagic, 4) != 0) return 0;
  const auto e = static_cast<TileEncoding>(data[8]);
  if (e != TileEncoding::kLogOdds16 && e != TileEncoding::kProbability8 &&
      e != TileEncoding::kMass8)
    return 0;
  const std::size_t width = payload_bytes(e) / kMapTileCells;  // bytes a cell: 1 or 2
  std::memcpy(out, data, kTileHeaderBytes);
  std::memcpy(out, kTileMagic, 4);
  std::uint8_t* cell = out + kTileHeaderBytes;
  std::size_t cells = 0;
  const std::size_t runs_end = len - 4;
  for (std::size_t at = kTileHeaderBytes; at < runs_end; at += 1 + width) {
    if (runs_end - at < 1 + width) return 0;
    const std::size_t count = data[at];
    if (count == 0 || count > kMapTileCells - cells) return 0;
    for (std::size_t k = 0; k < count; ++k, cell += width) std::memcpy(cell, data + at + 1, width);
    cells += count;
  }
  if (cells != kMapTileCells) return 0;
  std::memcpy(cell, data + runs_end, 4);
  return tile_file_bytes(e);
}

TileCheck check_tile(const TileBuffer& b, std::size_t size, TileEncoding encoding, TileKind kind,
                     double resolution_m, std::int32_t tx, std::int32_t ty, const TileDatum& datum,
                     std::uint32_t layer_crc) {
  TileHeader h;
  if (!parse_tile(b.bytes.data(), size, h)) return TileCheck::kCorrupt;
  if (h.encoding != encoding || h.kind != kind || std::fabs(h.resolution_m - resolution_m) > 1e-9 ||
      h.tx != tx || h.ty != ty || h.layer_crc != layer_crc || !h.datum.same(datum))
    return TileCheck::kForeign;
  return TileCheck::kOk;
}

// ---- Index ----------------------------------------------------------------------------------

TileStore::Index::Index(std::uint32_t max_tiles) : max_tiles_(max_tiles) {
  std::uint32_t cap = 16;
  while (cap < 2 * max_tiles) cap *= 2;
  mask_ = cap - 1;
  keys_.reset(new Key[cap]());
  used_.reset(new std::uint8_t[cap]());
}

std::uint32_t TileStore::Index::home(std::int32_t tx, std::int32_t ty) const {
  const std::uint64_t k = (static_cast<std::uint64_t>(static_cast<std::uint32_t>(tx)) << 32) |
                          static_cast<std::uint32_t>(ty);
  return static_cast<std::uint32_t>((k * 0x9E3779B97F4A7C15ull) >> 32) & mask_;
}

bool TileStore::Index::contains(std::int32_t tx, std::int32_t ty) const {
  for (std::uint32_t k = home(tx, ty);; k = (k + 1) & mask_) {
    if (used_[k] == 0) return false;
    if (keys_[k].tx == tx && keys_[k].ty == ty) return true;
  }
}

bool TileStore::Index::insert(std::int32_t tx, std::int32_t ty) {
  if (contains(tx, ty) || size_ >= max_tiles_) return false;
  std::uint32_t k = home(tx, ty);
  while (used_[k] != 0) k = (k + 1) & mask_;
  keys_[k] = {tx, ty};
  used_[k] = 1;
  ++size_;
  return true;
}

bool TileStore::Index::erase(std::int32_t tx, std::int32_t ty) {
  std::uint32_t k = home(tx, ty);
  for (;; k = (k + 1) & mask_) {
    if (used_[k] == 0) return false;
    if (keys_[k].tx == tx && keys_[k].ty == ty) break;
  }
  // Backward shift: pull later members of the probe run into the hole so that no lookup stops
  // early at it.
  used_[k] = 0;
  --size_;
  for (std::uint32_t n = (k + 1) & mask_; used_[n] != 0; n = (n + 1) & mask_) {
    const std::uint32_t h = home(keys_[n].tx, keys_[n].ty);
    // Move n into the hole k unless its home lies cyclically in (k, n].
    const bool stays = k <= n ? (h > k && h <= n) : (h > k || h <= n);
    if (stays) continue;
    keys_[k] = keys_[n];
    used_[k] = 1;
    used_[n] = 0;
    k = n;
  }
  return true;
}

// ---- TileStore ------------------------------------------------------------------------------

TileStore::TileStore(const Config& config, FileOps& files)
    : config_(config),
      files_(files),
      buffers_(new TileBuffer[config.buffers]),
      requests_(2 * static_cast<std::size_t>(1u << (32 - __builtin_clz(config.buffers)))),
      done_(2 * static_cast<std::size_t>(1u << (32 - __builtin_clz(config.buffers)))),
      tiles_dir_(config.state_dir + "/tiles") {
  for (int l = 0; l < config_.layer_count; ++l) {
    const LayerConfig& lc = config_.layers[static_cast<std::size_t>(l)];
    layer_crc_[static_cast<std::size_t>(l)] = crc32(lc.name.data(), lc.name.size());
    for (int k = 0; k < 2; ++k)
      index_[static_cast<std::size_t>(l) * 2 + static_cast<std::size_t>(k)] =
          std::make_unique<Index>(lc.max_tiles);
  }
}

TileStore::~TileStore() { stop(); }

void TileStore::start() {
  if (thread_.joinable()) return;
  stop_.store(false, std::memory_order_relaxed);
  thread_ = std::thread([this] { run(); });
}

void TileStore::stop() {
  if (!thread_.joinable()) return;
  stop_.store(true, std::memory_order_release);
  thread_.join();
}

void TileStore::open(const TileDatum& datum) {
  if (open_requested_.load(std::memory_order_relaxed)) return;
  datum_ = datum;
  open_requested_.store(true, std::memory_order_release);
}

bool TileStore::submit(const Request& r) { return requests_.push(r); }

std::string TileStore::tile_path(int layer, TileKind kind, std::int32_t tx, std::int32_t ty) const {
  return tiles_dir_ + "/" + config_.layers[static_cast<std::size_t>(layer)].name + "/" +
         kind_dir(kind) + "/" + std::to_string(tx) + "_" + std::to_string(ty) + ".tile";
}

void TileStore::format_path(int layer, TileKind kind, std::int32_t tx, std::int32_t ty,
                            const char* suffix) {
  std::snprintf(path_.data(), path_.size(), "%s/%s/%s/%d_%d.tile%s", tiles_dir_.c_str(),
                config_.layers[static_cast<std::size_t>(layer)].name.c_str(), kind_dir(kind), tx,
                ty, suffix);
}

bool TileStore::set_aside(const char* path) {
  for (int n = 1; n < 1000; ++n) {
    std::snprintf(path2_.data(), path2_.size(), "%.480s.rejected-%d", path, n);
    if (files_.exists(path2_.data()) != 0) continue;
    return files_.rename(path, path2_.data()) == 0;
  }
  return false;
}

void TileStore::run() {
  setpriority(PRIO_PROCESS, static_cast<id_t>(syscall(SYS_gettid)), config_.writer_nice);
  bool opened = false;
  for (;;) {
    const bool stopping = stop_.load(std::memory_order_acquire);
    if (!opened && open_requested_.load(std::memory_order_acquire)) {
      open_store();
      opened = true;
      ready_.store(true, std::memory_order_release);
    }
    // A batch: its writes' renames are made durable by one fsync per directory written (a
    // layer's seen or prior one) before any of them is answered.
    std::size_t n = 0;
    std::uint32_t dirs = 0;  // bit 2 x layer + kind: a tile written there (0 seen, 1 prior)
    Request r;
    while (opened && n < batch_.size() && requests_.pop(r)) {
      Result res = Result::kOk;
      switch (r.op) {
        case Op::kLoad: res = load(r); break;
        case Op::kWrite:
          res = write(r);
          if (res == Result::kOk)
            dirs |= 1u << (2u * r.layer + (r.kind == TileKind::kPrior ? 1u : 0u));
          break;
        case Op::kRemove: res = remove(r); break;
      }
      batch_[n++] = Done{r, res};
    }
    for (std::uint32_t d = 0; d < 2u * static_cast<std::uint32_t>(config_.layer_count); ++d) {
      if ((dirs & (1u << d)) == 0) continue;
      std::snprintf(path_.data(), path_.size(), "%s/%s/%s", tiles_dir_.c_str(),
                    config_.layers[d / 2].name.c_str(),
                    kind_dir((d & 1u) != 0 ? TileKind::kPrior : TileKind::kSeen));
      if (files_.fsync_dir(path_.data()) != 0) counters_.write_errors.inc();
      counters_.dir_syncs.inc();
    }
    // The answer ring holds twice the buffers and every request names a buffer or a removal
    // the cycle bounds the same way, so this waits only while the cycle is behind.
    for (std::size_t k = 0; k < n; ++k)
      while (!done_.push(batch_[k])) std::this_thread::sleep_for(std::chrono::milliseconds(1));
    if (stopping && n == 0) return;
    if (n == 0) std::this_thread::sleep_for(std::chrono::microseconds(config_.poll_period_us));
  }
}

void TileStore::open_store() {
  files_.mkdir(config_.state_dir.c_str());
  // The store's datum: another one means another field; its tiles are never mixed in.
  std::snprintf(path_.data(), path_.size(), "%s/datum", tiles_dir_.c_str());
  bool write_datum = true;
  if (files_.exists(path_.data()) == 1) {
    std::array<std::uint8_t, kTileDatumBytes> d{};
    const int fd = files_.open(path_.data(), O_RDONLY, 0);
    const std::int64_t n = fd >= 0 ? read_all(files_, fd, d.data(), d.size()) : fd;
    if (fd >= 0) files_.close(fd);
    const bool valid = n == static_cast<std::int64_t>(d.size()) &&
                       std::memcmp(d.data(), kDatumMagic, 4) == 0 &&
                       get<std::uint16_t>(d.data() + 4) == kVersion &&
                       crc32(d.data(), 32) == get<std::uint32_t>(d.data() + 32);
    const TileDatum stored{get<double>(d.data() + 8), get<double>(d.data() + 16),
                           get<double>(d.data() + 24)};
    if (valid && stored.same(datum_)) {
      write_datum = false;
    } else {
      // A damaged datum cannot vouch for its tiles either: the whole store goes aside.
      std::array<char, 512> dir{};
      std::snprintf(dir.data(), dir.size(), "%s", tiles_dir_.c_str());
      if (set_aside(dir.data()))
        counters_.foreign_stores.inc();
      else
        counters_.write_errors.inc();
    }
  }
  files_.mkdir(tiles_dir_.c_str());
  if (write_datum) {
    std::array<std::uint8_t, kTileDatumBytes> d{};
    std::memcpy(d.data(), kDatumMagic, 4);
    put<std::uint16_t>(d.data() + 4, kVersion);
    put<std::uint16_t>(d.data() + 6, static_cast<std::uint16_t>(kTileDatumBytes));
    put<double>(d.data() + 8, datum_.latitude_deg);
    put<double>(d.data() + 16, datum_.longitude_deg);
    put<double>(d.data() + 24, datum_.height_m);
    put<std::uint32_t>(d.data() + 32, crc32(d.data(), 32));
    std::snprintf(path_.data(), path_.size(), "%s/datum", tiles_dir_.c_str());
    std::snprintf(path2_.data(), path2_.size(), "%s/datum.tmp", tiles_dir_.c_str());
    if (write_atomic(files_, path2_.data(), path_.data(), d.data(), d.size()) != 0 ||
        files_.fsync_dir(tiles_dir_.c_str()) != 0)
      counters_.write_errors.inc();
  }
  for (int l = 0; l < config_.layer_count; ++l) {
    std::snprintf(path_.data(), path_.size(), "%s/%s", tiles_dir_.c_str(),
                  config_.layers[static_cast<std::size_t>(l)].name.c_str());
    files_.mkdir(path_.data());
    list_layer(l, TileKind::kPrior);
    list_layer(l, TileKind::kSeen);
  }
}

void TileStore::list_layer(int layer, TileKind kind) {
  std::snprintf(path_.data(), path_.size(), "%s/%s/%s", tiles_dir_.c_str(),
                config_.layers[static_cast<std::size_t>(layer)].name.c_str(), kind_dir(kind));
  // Both exist from the start: seen tiles are written here, priors may be delivered over the
  // bus (an empty prior directory is no prior).
  files_.mkdir(path_.data());
  struct Ctx {
    TileStore* store;
    Index* index;
    std::uint32_t refused = 0;
  } ctx{this, &index(layer, kind)};
  files_.list_dir(
      path_.data(),
      [](void* p, const char* name) {
        auto* c = static_cast<Ctx*>(p);
        int tx = 0, ty = 0, used = 0;
        // Only "<tx>_<ty>.tile" names are tiles; set-aside tiles are not. A "<tx>_<ty>.tile.tmp"
        // is a write a crash cut short (its tile is the old one, or none): removed.
        if (std::sscanf(name, "%d_%d.tile%n", &tx, &ty, &used) != 2 || used == 0) return;
        if (name[used] == 0) {
          if (!c->index->insert(tx, ty)) ++c->refused;
        } else if (std::strcmp(name + used, ".tmp") == 0) {
          std::snprintf(c->store->path2_.data(), c->store->path2_.size(), "%.400s/%.100s",
                        c->store->path_.data(), name);
          c->store->files_.unlink(c->store->path2_.data());
        }
      },
      &ctx);
  // Tiles beyond the index's capacity are left on disk, never read (counted as missing).
  counters_.missing_tiles.inc(ctx.refused);
}

TileStore::Result TileStore::load(const Request& r) {
  const LayerConfig& lc = config_.layers[r.layer];
  format_path(r.layer, r.kind, r.tx, r.ty, "");
  TileBuffer& b = buffers_[r.buffer];
  const int fd = files_.open(path_.data(), O_RDONLY, 0);
  if (fd == -ENOENT) {
    counters_.missing_tiles.inc();
    return Result::kMissing;
  }
  if (fd < 0) {
    counters_.read_errors.inc();
    return Result::kError;
  }
  // One byte more than a tile: a longer file is corrupt, not truncated to fit.
  std::array<std::uint8_t, 1> extra{};
  std::int64_t n = read_all(files_, fd, b.bytes.data(), tile_file_bytes(lc.encoding));
  if (n == static_cast<std::int64_t>(tile_file_bytes(lc.encoding)) &&
      read_all(files_, fd, extra.data(), 1) == 1)
    ++n;
  files_.close(fd);
  if (n < 0) {
    counters_.read_errors.inc();
    return Result::kError;
  }
  counters_.loads.inc();
  counters_.bytes_read.inc(static_cast<std::uint32_t>(n));
  const TileCheck c = check_tile(b, static_cast<std::size_t>(n), lc.encoding, r.kind,
                                 lc.resolution_m, r.tx, r.ty, datum_, layer_crc_[r.layer]);
  if (c == TileCheck::kOk) return Result::kOk;
  (c == TileCheck::kCorrupt ? counters_.corrupt_tiles : counters_.foreign_tiles).inc();
  if (!set_aside(path_.data())) counters_.write_errors.inc();
  return c == TileCheck::kCorrupt ? Result::kCorrupt : Result::kForeign;
}

TileStore::Result TileStore::write(const Request& r) {
  const LayerConfig& lc = config_.layers[r.layer];
  TileBuffer& b = buffers_[r.buffer];
  const std::size_t size = tile_file_bytes(lc.encoding);
  put<std::uint32_t>(b.bytes.data() + size - 4, crc32(b.bytes.data(), size - 4));
  format_path(r.layer, r.kind, r.tx, r.ty, ".tmp");
  std::memcpy(path2_.data(), path_.data(), path_.size());
  format_path(r.layer, r.kind, r.tx, r.ty, "");
  if (write_atomic(files_, path2_.data(), path_.data(), b.bytes.data(), size) != 0) {
    counters_.write_errors.inc();
    return Result::kError;
  }
  counters_.writes.inc();
  counters_.bytes_written.inc(static_cast<std::uint32_t>(size));
  return Result::kOk;
}

TileStore::Result TileStore::remove(const Request& r) {
  format_path(r.layer, r.kind, r.tx, r.ty, "");
  const int e = files_.unlink(path_.data());
  if (e != 0 && e != -ENOENT) {
    counters_.write_errors.inc();
    return Result::kError;
  }
  counters_.removes.inc();
  return Result::kOk;
}

}  // namespace fg::io
