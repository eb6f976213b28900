// Durable outputs: CRC-32 checksums of bytes and files, and publishing a finished
// temporary file (fsync, rename over the old one, fsync the folder), so that a
// kill, a full disk or a crash of the machine leaves either the old file or the
// new one whole, never half of one.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>

namespace kdem {

// zlib's CRC-32 of `n` bytes, continuing from `crc` (0 to start a new one).
std::uint32_t crc32_update(std::uint32_t crc, const void* data, std::size_t n);

// The CRC-32 of `length` bytes of `path` from `offset`. Throws std::runtime_error
// when the file cannot be read or holds fewer bytes.
std::uint32_t file_crc32(const std::string& path, std::uintmax_t offset, std::uintmax_t length);

// Flushes the finished file `tmp` to stable storage, renames it over `path` and
// (with `sync_folder`) flushes the folder's entry. Throws OutputError (tmp
// removed) when that fails.
void publish_file(const std::string& tmp, const std::string& path, bool sync_folder = true);

// Renames `from` to `to` (replacing it) and, with `sync_folder`, flushes the
// folder's entries; throws OutputError when that fails.
void rename_file(const std::string& from, const std::string& to, bool sync_folder = true);

// Throws OutputError for a write of `path` that failed with errno `err` (0: not
// known), saying what failed and what to do (a full disk, a file-size limit).
[[noreturn]] void throw_output_error(const std::string& path, const std::string& what, int err);

}  // namespace kdem
