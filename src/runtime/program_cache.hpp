// The on-disk cache of program binaries (private to the library).
#pragma once
#include <cstdint>
#include <string>
#include <vector>

namespace dvanet::rt {

uint64_t fnv1a(const std::string& s, uint64_t h = 1469598103934665603ull);
std::string hex(uint64_t v);  // 16 lower-case hex digits
bool mkdirs(const std::string& dir);  // mkdir -p; false when a part cannot be made

// Cache file: magic, u64 key length, key, u64 binary length, binary, u64 fnv1a(binary). read_cache
// returns false (and the caller rebuilds, then rewrites the entry) for a missing, foreign, truncated or
// damaged file; write_cache writes a unique temporary (NAME.tmp.PID.SEQ) and renames it into place, so
// a reader never sees half an entry; on any error it gives up, with one warning per process on stderr
// (a read-only or full cache directory means "no cache", never an error).
bool read_cache(const std::string& path, const std::string& key, std::vector<unsigned char>& bin);
// Removes the temporaries (NAME.bin.tmp.PID.SEQ) that processes which no longer exist left in `dir`
// (killed while writing an entry); those of live processes are left alone. Returns the count.
int remove_stale_cache_temps(const std::string& dir) noexcept;
void write_cache(const std::string& dir, const std::string& path, const std::string& key,
                 const std::vector<unsigned char>& bin) noexcept;

}  // namespace dvanet::rt
