// Minimal, strict ZIP reader for archives whose entries are STORED (compression method 0), as
// torch.save writes them. Works on a byte buffer that the caller keeps alive. Every offset and size
// read from the archive is validated against the buffer size (64-bit, overflow-checked); ZIP64 (the
// end-of-central-directory record, its locator and the per-entry extra field) is understood.
// Refused, with a WeightsError naming the file and the entry or offset: compressed or encrypted
// entries, multi-disk archives, names that are empty, over 1024 bytes or contain NUL, duplicate
// names, local headers that disagree with the central directory, overlapping entries, CRC mismatches.
#pragma once
#include <cstddef>
#include <cstdint>
#include <string>
#include <unordered_map>
#include <vector>

namespace dvanet::detail {

struct ZipEntry {
  std::string name;
  uint64_t header_offset = 0;  // of the local file header
  uint64_t data_offset = 0;    // first byte of the stored data
  uint64_t size = 0;           // stored size == uncompressed size
  uint32_t crc32 = 0;          // from the central directory
};

class ZipArchive {
 public:
  static constexpr size_t kMaxNameLength = 1024;

  // Parses the central directory of `data[0, size)`; `file` names the archive in error messages.
  ZipArchive(const uint8_t* data, size_t size, std::string file);

  const std::vector<ZipEntry>& entries() const { return entries_; }
  // nullptr when absent.
  const ZipEntry* find(const std::string& name) const;
  // Pointer to the entry's stored bytes (entry.size of them), after checking its CRC-32 once.
  const uint8_t* data(const ZipEntry& entry) const;
  const std::string& file() const { return file_; }

 private:
  const uint8_t* base_;
  size_t size_;
  std::string file_;
  std::vector<ZipEntry> entries_;
  std::unordered_map<std::string, size_t> by_name_;
  mutable std::vector<uint8_t> crc_checked_;  // data() verifies each entry's CRC once
};

// CRC-32 (ISO-HDLC, the ZIP checksum) of a byte range; `crc` continues a previous value.
uint32_t crc32(const uint8_t* data, size_t n, uint32_t crc = 0);

}  // namespace dvanet::detail
