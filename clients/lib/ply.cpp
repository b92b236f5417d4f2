#include "clients/lib/ply.h"

#include <cstring>

#include "storage/files.h"

namespace hazmap::client {

Status WritePly(const std::filesystem::path& path, const PlyPoints& p) {
  const bool with_i = !p.intensity.empty(), with_n = !p.normal.empty(), with_c = !p.rgb.empty(),
             with_l = !p.label.empty();
  if (p.xyz.size() % 3 != 0 || (with_i && p.intensity.size() != p.size()) ||
      (with_n && p.normal.size() != p.xyz.size()) || (with_c && p.rgb.size() != p.size()) ||
      (with_l && (p.label.size() != p.size() || p.label_confidence.size() != p.size()))) {
    return InvalidArgument("PLY attribute arrays do not match the point count");
  }
  std::string out =
      "ply\nformat binary_little_endian 1.0\ncomment written by hazmap\nelement vertex " +
      std::to_string(p.size()) + "\nproperty float x\nproperty float y\nproperty float z\n";
  if (with_i) out += "property float intensity\n";
  if (with_n) out += "property float nx\nproperty float ny\nproperty float nz\n";
  if (with_c) out += "property uchar red\nproperty uchar green\nproperty uchar blue\n";
  if (with_l) out += "property ushort label\nproperty float label_confidence\n";
  out += "end_header\n";
  const size_t header = out.size();
  const size_t stride =
      12 + (with_i ? 4 : 0) + (with_n ? 12 : 0) + (with_c ? 3 : 0) + (with_l ? 6 : 0);
  out.resize(header + stride * p.size());
  char* dst = out.data() + header;
  for (size_t i = 0; i < p.size(); ++i, dst += stride) {
    char* at = dst;
    std::memcpy(at, &p.xyz[3 * i], 12);  // x86-64 and aarch64 are little-endian
    at += 12;
    if (with_i) std::memcpy(at, &p.intensity[i], 4), at += 4;
    if (with_n) std::memcpy(at, &p.normal[3 * i], 12), at += 12;
    if (with_c) {
      const uint8_t c[3] = {uint8_t(p.rgb[i] >> 16), uint8_t(p.rgb[i] >> 8), uint8_t(p.rgb[i])};
      std::memcpy(at, c, 3), at += 3;
    }
    if (with_l) {
      const uint16_t l = uint16_t(p.label[i]);
      std::memcpy(at, &l, 2);
      std::memcpy(at + 2, &p.label_confidence[i], 4);
    }
  }
  return storage::WriteFileAtomic(path, out);
}

}  // namespace hazmap::client
