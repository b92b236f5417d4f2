#include "clients/lib/ply.h"

#include <cstring>

#include "storage/files.h"

namespace hazmap::client {

Status WritePly(const std::filesystem::path& path, const PlyPoints& p) {
  const bool with_i = !p.intensity.empty(), with_n = !p.normal.empty();
  if (p.xyz.size() % 3 != 0 || (with_i && p.intensity.size() != p.size()) ||
      (with_n && p.normal.size() != p.xyz.size())) {
    return InvalidArgument("PLY attribute arrays do not match the point count");
  }
  std::string out =
      "ply\nformat binary_little_endian 1.0\ncomment written by hazmap\nelement vertex " +
      std::to_string(p.size()) + "\nproperty float x\nproperty float y\nproperty float z\n";
  if (with_i) out += "property float intensity\n";
  if (with_n) out += "property float nx\nproperty float ny\nproperty float nz\n";
  out += "end_header\n";
  const size_t header = out.size();
  const size_t stride = 12 + (with_i ? 4 : 0) + (with_n ? 12 : 0);
  out.resize(header + stride * p.size());
  char* dst = out.data() + header;
  for (size_t i = 0; i < p.size(); ++i, dst += stride) {
    std::memcpy(dst, &p.xyz[3 * i], 12);  // x86-64 and aarch64 are little-endian
    if (with_i) std::memcpy(dst + 12, &p.intensity[i], 4);
    if (with_n) std::memcpy(dst + (with_i ? 16 : 12), &p.normal[3 * i], 12);
  }
  return storage::WriteFileAtomic(path, out);
}

}  // namespace hazmap::client
