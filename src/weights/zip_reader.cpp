#include "weights/zip_reader.hpp"

#include <algorithm>
#include <array>
#include <cstring>

#include "weights/weights_internal.hpp"

namespace dvanet::detail {
namespace {

constexpr uint32_t kLocalSig = 0x04034b50u;
constexpr uint32_t kCentralSig = 0x02014b50u;
constexpr uint32_t kEocdSig = 0x06054b50u;
constexpr uint32_t kEocd64Sig = 0x06064b50u;
constexpr uint32_t kLocator64Sig = 0x07064b50u;
constexpr uint64_t kEocdSize = 22, kLocatorSize = 20, kEocd64Size = 56, kCentralSize = 46, kLocalSize = 30;
constexpr uint16_t kZip64ExtraId = 0x0001;

struct CrcTables {
  std::array<std::array<uint32_t, 256>, 8> t{};
  CrcTables() {
    for (uint32_t b = 0; b < 256; ++b) {
      uint32_t c = b;
      for (int k = 0; k < 8; ++k) c = (c & 1u) ? (c >> 1) ^ 0xEDB88320u : (c >> 1);
      t[0][b] = c;
    }
    // t[k][b]: the register after byte b followed by k zero bytes.
    for (int k = 1; k < 8; ++k)
      for (uint32_t b = 0; b < 256; ++b) t[k][b] = (t[k - 1][b] >> 8) ^ t[0][t[k - 1][b] & 0xffu];
  }
};

const CrcTables& crc_tables() {
  static const CrcTables tables;
  return tables;
}

std::string hex32(uint32_t v) {
  static const char* h = "0123456789abcdef";
  std::string s = "0x";
  for (int i = 7; i >= 0; --i) s += h[(v >> (4 * i)) & 15u];
  return s;
}

}  // namespace

uint32_t crc32(const uint8_t* p, size_t n, uint32_t crc) {
  const auto& t = crc_tables().t;
  uint32_t c = ~crc;
  while (n >= 8) {
    const uint32_t lo = c ^ rd32(p);
    c = t[7][lo & 0xffu] ^ t[6][(lo >> 8) & 0xffu] ^ t[5][(lo >> 16) & 0xffu] ^ t[4][lo >> 24] ^
        t[3][p[4]] ^ t[2][p[5]] ^ t[1][p[6]] ^ t[0][p[7]];
    p += 8;
    n -= 8;
  }
  while (n--) c = (c >> 8) ^ t[0][(c ^ *p++) & 0xffu];
  return ~c;
}

ZipArchive::ZipArchive(const uint8_t* data, size_t size, std::string file)
    : base_(data), size_(size), file_(std::move(file)) {
  const uint64_t fsize = size;
  auto bad = [&](const std::string& msg) { fail(file_, "zip: " + msg); };
  // [off, off + n) inside [0, limit)?
  auto fits = [](uint64_t off, uint64_t n, uint64_t limit) {
    uint64_t end;
    return !add_overflows(off, n, &end) && end <= limit;
  };

  if (fsize < kEocdSize)
    bad("file is " + std::to_string(fsize) + " bytes, too small for a zip archive (truncated?)");

  // --- end of central directory: the comment (<= 65535 bytes) must end exactly at the end of file ---
  uint64_t eocd = UINT64_MAX;
  const uint64_t lowest = fsize - kEocdSize > 0xffffu ? fsize - kEocdSize - 0xffffu : 0;
  for (uint64_t pos = fsize - kEocdSize + 1; pos-- > lowest;) {
    if (rd32(base_ + pos) == kEocdSig && pos + kEocdSize + rd16(base_ + pos + 20) == fsize) {
      eocd = pos;
      break;
    }
  }
  if (eocd == UINT64_MAX)
    bad("no end-of-central-directory record in the last " + std::to_string(fsize - lowest) +
        " bytes (not a zip archive, or truncated)");

  const uint8_t* e = base_ + eocd;
  uint64_t disk = rd16(e + 4), cd_disk = rd16(e + 6), n_disk = rd16(e + 8), n_total = rd16(e + 10);
  uint64_t cd_size = rd32(e + 12), cd_offset = rd32(e + 16);
  uint64_t cd_limit = eocd;  // the central directory must end before this offset

  const bool has_locator = eocd >= kLocatorSize && rd32(e - kLocatorSize) == kLocator64Sig;
  const bool sentinel = disk == 0xffffu || cd_disk == 0xffffu || n_disk == 0xffffu || n_total == 0xffffu ||
                        cd_size == 0xffffffffu || cd_offset == 0xffffffffu;
  if (has_locator) {
    const uint64_t loc = eocd - kLocatorSize;
    const uint8_t* l = base_ + loc;
    const uint64_t e64 = rd64(l + 8);
    if (rd32(l + 4) != 0 || rd32(l + 16) > 1)
      bad("ZIP64 locator at offset " + std::to_string(loc) + " describes a multi-disk archive (unsupported)");
    if (!fits(e64, kEocd64Size, loc))
      bad("ZIP64 locator at offset " + std::to_string(loc) + " points to offset " + std::to_string(e64) +
          ", outside the file");
    const uint8_t* z = base_ + e64;
    if (rd32(z) != kEocd64Sig)
      bad("no ZIP64 end-of-central-directory record at offset " + std::to_string(e64) + " (bad signature)");
    const uint64_t rec = rd64(z + 4);
    if (rec < kEocd64Size - 12 || !fits(e64 + 12, rec, loc))
      bad("ZIP64 end-of-central-directory record at offset " + std::to_string(e64) + " has bad size " +
          std::to_string(rec));
    const uint64_t d64 = rd32(z + 16), cd64 = rd32(z + 20), nd64 = rd64(z + 24), nt64 = rd64(z + 32);
    const uint64_t cs64 = rd64(z + 40), co64 = rd64(z + 48);
    auto agree = [&](uint64_t v32, uint64_t sentinel32, uint64_t v64, const char* what) {
      if (v32 != sentinel32 && v32 != v64)
        bad(std::string("end-of-central-directory records disagree on the ") + what + " (" +
            std::to_string(v32) + " vs ZIP64 " + std::to_string(v64) + ")");
    };
    agree(disk, 0xffffu, d64, "disk number");
    agree(cd_disk, 0xffffu, cd64, "central directory disk");
    agree(n_disk, 0xffffu, nd64, "entry count of this disk");
    agree(n_total, 0xffffu, nt64, "entry count");
    agree(cd_size, 0xffffffffu, cs64, "central directory size");
    agree(cd_offset, 0xffffffffu, co64, "central directory offset");
    disk = d64, cd_disk = cd64, n_disk = nd64, n_total = nt64, cd_size = cs64, cd_offset = co64;
    cd_limit = e64;
  } else if (sentinel) {
    bad("end-of-central-directory record at offset " + std::to_string(eocd) +
        " needs ZIP64 values but there is no ZIP64 locator");
  }
  if (disk != 0 || cd_disk != 0 || n_disk != n_total) bad("multi-disk archives are not supported");
  if (!fits(cd_offset, cd_size, cd_limit))
    bad("central directory [" + std::to_string(cd_offset) + ", +" + std::to_string(cd_size) +
        ") does not fit before offset " + std::to_string(cd_limit) + " (file size " + std::to_string(fsize) +
        ")");
  if (n_total > cd_size / kCentralSize)
    bad("end-of-central-directory claims " + std::to_string(n_total) + " entries but the " +
        std::to_string(cd_size) + "-byte central directory holds at most " + std::to_string(cd_size / kCentralSize));

  // --- central directory ---
  entries_.reserve(size_t(n_total));
  const uint64_t cd_end = cd_offset + cd_size;
  uint64_t p = cd_offset;
  for (uint64_t i = 0; i < n_total; ++i) {
    const std::string where = "central directory entry #" + std::to_string(i) + " at offset " + std::to_string(p);
    if (!fits(p, kCentralSize, cd_end)) bad(where + " runs past the end of the central directory");
    const uint8_t* c = base_ + p;
    if (rd32(c) != kCentralSig) bad(where + ": bad signature " + hex32(rd32(c)));
    const uint16_t flags = rd16(c + 8), method = rd16(c + 10);
    const uint32_t crc = rd32(c + 16);
    uint64_t csize = rd32(c + 20), usize = rd32(c + 24);
    const uint64_t nlen = rd16(c + 28), xlen = rd16(c + 30), clen = rd16(c + 32);
    uint64_t disk_start = rd16(c + 34);
    uint64_t lofs = rd32(c + 42);
    if (nlen == 0) bad(where + " has an empty name");
    if (nlen > kMaxNameLength)
      bad(where + " has a name of " + std::to_string(nlen) + " bytes (limit " + std::to_string(kMaxNameLength) + ")");
    if (!fits(p + kCentralSize, nlen + xlen + clen, cd_end))
      bad(where + ": name/extra/comment lengths (" + std::to_string(nlen) + "/" + std::to_string(xlen) + "/" +
          std::to_string(clen) + ") run past the end of the central directory");
    std::string name(reinterpret_cast<const char*>(c + kCentralSize), size_t(nlen));
    const std::string ename = "zip entry " + quote(name);
    if (name.find('\0') != std::string::npos) bad(ename + " has a NUL byte in its name");
    if (flags & 0x0041u) bad(ename + " is encrypted");
    if (method != 0)
      bad(ename + " is compressed (method " + std::to_string(method) + (method == 8 ? ", deflate" : "") +
          "); only stored (uncompressed) entries are supported - was the archive re-packed by a zip tool?");

    // ZIP64 extended information: the 8-byte values of the fields that hold 0xffffffff, in this order.
    const bool need_u = usize == 0xffffffffu, need_c = csize == 0xffffffffu, need_o = lofs == 0xffffffffu,
               need_d = disk_start == 0xffffu;
    bool got_zip64 = false;
    const uint8_t* x = c + kCentralSize + nlen;
    uint64_t q = 0;
    while (q < xlen) {
      if (xlen - q < 4) bad(ename + ": malformed extra field (" + std::to_string(xlen - q) + " stray bytes)");
      const uint16_t id = rd16(x + q), len = rd16(x + q + 2);
      if (len > xlen - q - 4) bad(ename + ": extra field 0x" + hex32(id).substr(6) + " runs past its end");
      if (id == kZip64ExtraId) {
        if (got_zip64) bad(ename + ": two ZIP64 extra fields");
        got_zip64 = true;
        const uint8_t* z = x + q + 4;
        uint64_t k = 0;
        auto take8 = [&](uint64_t* v) {
          if (len - k < 8) bad(ename + ": ZIP64 extra field too short (" + std::to_string(len) + " bytes)");
          *v = rd64(z + k);
          k += 8;
        };
        if (need_u) take8(&usize);
        if (need_c) take8(&csize);
        if (need_o) take8(&lofs);
        if (need_d) {
          if (len - k < 4) bad(ename + ": ZIP64 extra field too short (" + std::to_string(len) + " bytes)");
          disk_start = rd32(z + k);
        }
      }
      q += 4 + uint64_t(len);
    }
    if ((need_u || need_c || need_o || need_d) && !got_zip64)
      bad(ename + " has 0xffffffff sizes/offset but no ZIP64 extra field");
    if (disk_start != 0) bad(ename + " starts on disk " + std::to_string(disk_start) + " (multi-disk archive)");
    if (csize != usize)
      bad("stored " + ename + " has compressed size " + std::to_string(csize) + " != size " + std::to_string(usize));

    // --- local header ---
    const std::string lwhere = "local header of " + ename + " at offset " + std::to_string(lofs);
    if (!fits(lofs, kLocalSize, cd_offset)) bad(lwhere + " is outside the entry data area (ends at " +
                                                std::to_string(cd_offset) + ")");
    const uint8_t* h = base_ + lofs;
    if (rd32(h) != kLocalSig) bad(lwhere + ": bad signature " + hex32(rd32(h)));
    const uint16_t lflags = rd16(h + 6), lmethod = rd16(h + 8);
    const uint32_t lcrc = rd32(h + 14);
    const uint64_t lcsize = rd32(h + 18), lusize = rd32(h + 22);
    const uint64_t lnlen = rd16(h + 26), lxlen = rd16(h + 28);
    if (!fits(lofs + kLocalSize, lnlen + lxlen, cd_offset)) bad(lwhere + ": name/extra run past the entry data area");
    if (lnlen != nlen || std::memcmp(h + kLocalSize, c + kCentralSize, size_t(nlen)) != 0)
      bad(lwhere + ": name " + quote(std::string(reinterpret_cast<const char*>(h + kLocalSize), size_t(lnlen))) +
          " differs from the central directory");
    if (lmethod != method || (lflags & 0x0041u))
      bad(lwhere + ": method/flags differ from the central directory");
    // With bit 3 (data descriptor) the local CRC and sizes may be zero; otherwise they must match
    // (0xffffffff = the value is in the local ZIP64 extra field).
    const bool descriptor = (lflags & 0x0008u) != 0;
    auto local_ok = [&](uint64_t local, uint64_t central, bool may_be_zip64) {
      if (local == central) return true;
      if (descriptor && local == 0) return true;
      return may_be_zip64 && local == 0xffffffffu;
    };
    if (!local_ok(lcrc, crc, false) || !local_ok(lcsize, csize, true) || !local_ok(lusize, usize, true))
      bad(lwhere + ": CRC/sizes (" + hex32(lcrc) + ", " + std::to_string(lcsize) + ", " + std::to_string(lusize) +
          ") differ from the central directory (" + hex32(crc) + ", " + std::to_string(csize) + ", " +
          std::to_string(usize) + ")");
    if (lcsize == 0xffffffffu || lusize == 0xffffffffu) {
      // Both 8-byte sizes are in the local ZIP64 extra field.
      const uint8_t* lx = h + kLocalSize + lnlen;
      bool found = false;
      for (uint64_t r = 0; r + 4 <= lxlen;) {
        const uint16_t id = rd16(lx + r), len = rd16(lx + r + 2);
        if (len > lxlen - r - 4) break;
        if (id == kZip64ExtraId && len >= 16) {
          found = true;
          if (rd64(lx + r + 4) != usize || rd64(lx + r + 12) != csize)
            bad(lwhere + ": ZIP64 sizes differ from the central directory");
        }
        r += 4 + uint64_t(len);
      }
      if (!found) bad(lwhere + " has 0xffffffff sizes but no ZIP64 extra field");
    }
    ZipEntry entry;
    entry.name = std::move(name);
    entry.header_offset = lofs;
    entry.data_offset = lofs + kLocalSize + lnlen + lxlen;
    entry.size = usize;
    entry.crc32 = crc;
    if (!fits(entry.data_offset, entry.size, cd_offset))
      bad(ename + ": data [" + std::to_string(entry.data_offset) + ", +" + std::to_string(entry.size) +
          ") runs past the entry data area (ends at " + std::to_string(cd_offset) + ", file size " +
          std::to_string(fsize) + ")");
    if (!by_name_.emplace(entry.name, entries_.size()).second) bad("duplicate entry name " + quote(entry.name));
    entries_.push_back(std::move(entry));
    p += kCentralSize + nlen + xlen + clen;
  }
  if (p != cd_end)
    bad(std::to_string(cd_end - p) + " unexplained bytes at the end of the central directory (entry count " +
        std::to_string(n_total) + " too small?)");

  // --- entries must not overlap ---
  std::vector<size_t> order(entries_.size());
  for (size_t i = 0; i < order.size(); ++i) order[i] = i;
  std::sort(order.begin(), order.end(),
            [&](size_t a, size_t b) { return entries_[a].header_offset < entries_[b].header_offset; });
  for (size_t i = 1; i < order.size(); ++i) {
    const ZipEntry& a = entries_[order[i - 1]];
    const ZipEntry& b = entries_[order[i]];
    if (a.data_offset + a.size > b.header_offset)
      bad("entries " + quote(a.name) + " and " + quote(b.name) + " overlap");
  }
  crc_checked_.assign(entries_.size(), 0);
}

const ZipEntry* ZipArchive::find(const std::string& name) const {
  auto it = by_name_.find(name);
  return it == by_name_.end() ? nullptr : &entries_[it->second];
}

const uint8_t* ZipArchive::data(const ZipEntry& entry) const {
  const size_t i = size_t(&entry - entries_.data());
  if (i >= entries_.size() || &entries_[i] != &entry) fail(file_, "zip: entry not from this archive");
  const uint8_t* d = base_ + entry.data_offset;
  if (!crc_checked_[i]) {
    const uint32_t got = crc32(d, size_t(entry.size));
    if (got != entry.crc32)
      fail(file_, "zip: zip entry " + quote(entry.name) + " fails its CRC-32 check (stored " + hex32(entry.crc32) +
                      ", computed " + hex32(got) + "): the file is corrupt");
    crc_checked_[i] = 1;
  }
  return d;
}

}  // namespace dvanet::detail
