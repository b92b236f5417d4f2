#include "ingest/pcd.h"

#include <pcl/PCLPointCloud2.h>
#include <pcl/io/pcd_io.h>

#include <charconv>
#include <cstring>
#include <fstream>
#include <limits>
#include <sstream>

#include "storage/files.h"

namespace hazmap::ingest {
namespace {

Status Bad(const std::string& name, int line, const std::string& what) {
  return InvalidArgument(name + (line > 0 ? " line " + std::to_string(line) : "") + ": " + what);
}

// One field value from an unaligned PCL buffer.
template <typename T>
double Load(const uint8_t* p) {
  T v;
  std::memcpy(&v, p, sizeof v);
  return static_cast<double>(v);
}

// Digits only, within uint64 (from_chars: 21 digits are false, not an exception).
bool ParseUint(const std::string& s, uint64_t& out) {
  if (s.empty() || s.find_first_not_of("0123456789") != std::string::npos) return false;
  return std::from_chars(s.data(), s.data() + s.size(), out).ec == std::errc();
}

}  // namespace

Result<PcdHeader> ReadPcdHeader(const std::filesystem::path& path, const std::string& name) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return NotFound(name + ": cannot open file");
  PcdHeader h;
  std::string line;
  int line_no = 0;
  bool have_fields = false, have_size = false, have_type = false, have_count = false,
       have_width = false, have_height = false, have_points = false;
  while (std::getline(in, line)) {
    ++line_no;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.empty() || line[0] == '#') continue;
    std::istringstream ss(line);
    std::string key;
    ss >> key;
    std::vector<std::string> values;
    for (std::string v; ss >> v;) values.push_back(v);
    if (key == "VERSION") {
      continue;
    } else if (key == "FIELDS") {
      h.fields = values;
      have_fields = true;
    } else if (key == "SIZE" || key == "COUNT") {
      std::vector<int>& target = key == "SIZE" ? h.sizes : h.counts;
      for (const std::string& v : values) {
        uint64_t n = 0;
        if (!ParseUint(v, n) || n == 0 || n > 8192) {
          return Bad(name, line_no, key + " entry '" + v + "' is not a positive integer");
        }
        target.push_back(static_cast<int>(n));
      }
      (key == "SIZE" ? have_size : have_count) = true;
    } else if (key == "TYPE") {
      for (const std::string& v : values) {
        if (v.size() != 1 || std::string("FIU").find(v[0]) == std::string::npos) {
          return Bad(name, line_no, "TYPE entry '" + v + "' is not F, I or U");
        }
        h.types.push_back(v[0]);
      }
      have_type = true;
    } else if (key == "WIDTH" || key == "HEIGHT" || key == "POINTS") {
      uint64_t n = 0;
      // PCL holds them in 32 bits; below that, WIDTH*HEIGHT cannot wrap.
      if (values.size() != 1 || !ParseUint(values[0], n) || n > UINT32_MAX) {
        return Bad(name, line_no, key + " needs one integer in [0, 2^32)");
      }
      if (key == "WIDTH") h.width = n, have_width = true;
      if (key == "HEIGHT") h.height = n, have_height = true;
      if (key == "POINTS") h.points = n, have_points = true;
    } else if (key == "VIEWPOINT") {
      if (values.size() != 7) return Bad(name, line_no, "VIEWPOINT needs 7 numbers");
    } else if (key == "DATA") {
      if (values.size() != 1 ||
          (values[0] != "ascii" && values[0] != "binary" && values[0] != "binary_compressed")) {
        return Bad(name, line_no, "DATA must be ascii, binary or binary_compressed");
      }
      h.data = values[0];
      h.header_bytes = static_cast<uint64_t>(in.tellg());
      break;
    } else {
      return Bad(name, line_no, "unknown header keyword '" + key + "'");
    }
  }
  if (h.data.empty()) return Bad(name, 0, "no DATA line: not a PCD file or header truncated");
  if (!have_fields || !have_size || !have_type) {
    return Bad(name, 0, "header lacks one of FIELDS, SIZE, TYPE");
  }
  if (!have_count) h.counts.assign(h.fields.size(), 1);
  if (h.sizes.size() != h.fields.size() || h.types.size() != h.fields.size() ||
      h.counts.size() != h.fields.size()) {
    return Bad(name, 0,
               "field count mismatch: FIELDS has " + std::to_string(h.fields.size()) +
                   " entries, SIZE " + std::to_string(h.sizes.size()) + ", TYPE " +
                   std::to_string(h.types.size()) + ", COUNT " + std::to_string(h.counts.size()));
  }
  if (!have_width || !have_height) return Bad(name, 0, "header lacks WIDTH or HEIGHT");
  if (!have_points) h.points = h.width * h.height;
  if (h.width * h.height != h.points) {
    return Bad(name, 0,
               "WIDTH*HEIGHT = " + std::to_string(h.width * h.height) +
                   " but POINTS = " + std::to_string(h.points));
  }
  for (size_t i = 0; i < h.fields.size(); ++i) {
    const int size = h.sizes[i];
    const bool known = h.types[i] == 'F' ? (size == 4 || size == 8)
                                         : (size == 1 || size == 2 || size == 4 || size == 8);
    if (!known) {
      return Bad(name, 0,
                 "field '" + h.fields[i] + "' has TYPE " + h.types[i] + " with SIZE " +
                     std::to_string(size) + ", which is not a PCD scalar type");
    }
  }
  for (const char* axis : {"x", "y", "z"}) {
    bool found = false;
    for (size_t i = 0; i < h.fields.size(); ++i) {
      if (h.fields[i] != axis) continue;
      found = true;
      if (h.types[i] != 'F' || (h.sizes[i] != 4 && h.sizes[i] != 8) || h.counts[i] != 1) {
        return Bad(name, 0, std::string("field ") + axis + " must be a float32 or float64 scalar");
      }
    }
    if (!found) return Bad(name, 0, std::string("no field '") + axis + "'");
  }
  const uint64_t file_bytes = std::filesystem::file_size(path);
  const uint64_t body = file_bytes - h.header_bytes;
  uint64_t step = 0, values = 0;  // bytes and values a point
  for (size_t i = 0; i < h.fields.size(); ++i) {
    step += uint64_t(h.sizes[i]) * h.counts[i];
    values += uint64_t(h.counts[i]);
  }
  // PCL sizes its buffer by POINTS before it reads the body, so the body must
  // be able to hold them: else a small file claiming 4e9 points would take
  // gigabytes (found by a 12-byte ascii body).
  if (h.data == "ascii") {
    const uint64_t need = 2 * values * h.points;  // a digit and a separator a value at least
    if (body < need) {
      return Bad(name, 0,
                 "truncated body: " + std::to_string(h.points) + " ascii points need at least " +
                     std::to_string(need) + " bytes, the file has " + std::to_string(body));
    }
  } else if (h.data == "binary") {
    const uint64_t need = step * h.points;
    if (body < need) {
      return Bad(name, 0,
                 "truncated body: " + std::to_string(h.points) + " points need " +
                     std::to_string(need) + " bytes, the file has " + std::to_string(body));
    }
  } else if (h.data == "binary_compressed") {
    uint32_t sizes[2] = {0, 0};
    if (body < sizeof sizes) return Bad(name, 0, "truncated body: no compressed size");
    in.clear();
    in.seekg(static_cast<std::streamoff>(h.header_bytes));
    in.read(reinterpret_cast<char*>(sizes), sizeof sizes);
    if (body - sizeof sizes < sizes[0]) {
      return Bad(name, 0,
                 "truncated body: compressed data of " + std::to_string(sizes[0]) +
                     " bytes, the file has " + std::to_string(body - sizeof sizes));
    }
    // LZF expands at most 88-fold (264 bytes from a 3-byte back reference).
    if (uint64_t(sizes[1]) != step * h.points ||
        uint64_t(sizes[1]) > 88 * uint64_t(sizes[0]) + 64) {
      return Bad(name, 0,
                 "compressed body: " + std::to_string(sizes[0]) + " bytes that expand to " +
                     std::to_string(sizes[1]) + ", but " + std::to_string(h.points) +
                     " points need " + std::to_string(step * h.points));
    }
  }
  return h;
}

Result<PointCloud> ReadPcd(const std::filesystem::path& path, const std::string& name) {
  HAZMAP_ASSIGN_OR_RETURN(PcdHeader header, ReadPcdHeader(path, name));
  pcl::PCLPointCloud2 blob;
  pcl::PCDReader reader;
  if (reader.read(path.string(), blob) < 0) {
    return InvalidArgument(name + ": PCL could not read the point data (corrupt body)");
  }
  const size_t n = static_cast<size_t>(blob.width) * blob.height;
  if (n != header.points) {
    return InvalidArgument(name + ": body holds " + std::to_string(n) + " points, header says " +
                           std::to_string(header.points));
  }
  auto field = [&](const std::string& f) -> const pcl::PCLPointField* {
    for (const auto& pf : blob.fields) {
      if (pf.name == f) return &pf;
    }
    return nullptr;
  };
  auto reader_for = [&](const pcl::PCLPointField* f) {
    return [f, &blob](size_t i) -> double {
      const uint8_t* p = blob.data.data() + i * blob.point_step + f->offset;
      switch (f->datatype) {
        case pcl::PCLPointField::FLOAT32:
          return Load<float>(p);
        case pcl::PCLPointField::FLOAT64:
          return Load<double>(p);
        case pcl::PCLPointField::UINT8:
          return Load<uint8_t>(p);
        case pcl::PCLPointField::UINT16:
          return Load<uint16_t>(p);
        case pcl::PCLPointField::UINT32:
          return Load<uint32_t>(p);
        case pcl::PCLPointField::INT8:
          return Load<int8_t>(p);
        case pcl::PCLPointField::INT16:
          return Load<int16_t>(p);
        case pcl::PCLPointField::INT32:
          return Load<int32_t>(p);
        case pcl::PCLPointField::INT64:
          return Load<int64_t>(p);
        case pcl::PCLPointField::UINT64:
          return Load<uint64_t>(p);
        default:  // ReadPcdHeader admits no other TYPE/SIZE pair
          return std::numeric_limits<double>::quiet_NaN();
      }
    };
  };
  const auto* fx = field("x");
  const auto* fy = field("y");
  const auto* fz = field("z");
  if (!fx || !fy || !fz) return InvalidArgument(name + ": no x, y, z fields");
  const auto* fi = field("intensity");
  const auto* ft = field("t");
  auto rx = reader_for(fx), ry = reader_for(fy), rz = reader_for(fz);
  PointCloud cloud;
  cloud.xyz_m.resize(n);
  for (size_t i = 0; i < n; ++i) {
    cloud.xyz_m[i] = Eigen::Vector3f(static_cast<float>(rx(i)), static_cast<float>(ry(i)),
                                     static_cast<float>(rz(i)));
  }
  auto scalar = [&](const pcl::PCLPointField* f, std::vector<float>& out) {
    if (!f) return;
    auto read = reader_for(f);
    out.resize(n);
    for (size_t i = 0; i < n; ++i) out[i] = static_cast<float>(read(i));
  };
  scalar(fi, cloud.intensity);
  scalar(ft, cloud.t_s);
  return cloud;
}

Result<PcdColors> ReadPcdColors(const std::filesystem::path& path, const std::string& name) {
  Result<PcdHeader> header = ReadPcdHeader(path, name);
  if (!header.ok()) return header.status();
  pcl::PCLPointCloud2 blob;
  pcl::PCDReader reader;
  if (reader.read(path.string(), blob) < 0)
    return InvalidArgument(name + ": PCL could not read the point data (corrupt body)");
  const pcl::PCLPointField* f = nullptr;
  for (const auto& pf : blob.fields)
    if (pf.name == "rgb" || pf.name == "rgba") f = &pf;
  if (!f ||
      (f->datatype != pcl::PCLPointField::FLOAT32 && f->datatype != pcl::PCLPointField::UINT32))
    return InvalidArgument(name + ": no packed rgb/rgba field (4 bytes) to read colours from");
  PcdColors out;
  out.width = blob.width;
  out.height = blob.height;
  const size_t n = size_t(blob.width) * blob.height;
  out.rgb.resize(3 * n);
  for (size_t i = 0; i < n; ++i) {
    const auto packed =
        static_cast<uint32_t>(Load<uint32_t>(blob.data.data() + i * blob.point_step + f->offset));
    out.rgb[3 * i] = uint8_t(packed >> 16);
    out.rgb[3 * i + 1] = uint8_t(packed >> 8);
    out.rgb[3 * i + 2] = uint8_t(packed);
  }
  return out;
}

Status WritePcdBinary(const std::filesystem::path& path, const PointCloud& cloud) {
  const bool with_i = cloud.has_intensity();
  const bool with_t = cloud.has_time();
  std::ostringstream out;
  const int fields = 3 + int{with_i} + int{with_t};
  out << "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z"
      << (with_i ? " intensity" : "") << (with_t ? " t" : "") << "\nSIZE";
  for (int i = 0; i < fields; ++i) out << " 4";
  out << "\nTYPE";
  for (int i = 0; i < fields; ++i) out << " F";
  out << "\nCOUNT";
  for (int i = 0; i < fields; ++i) out << " 1";
  out << "\nWIDTH " << cloud.size() << "\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS "
      << cloud.size() << "\nDATA binary\n";
  std::string bytes = out.str();
  const size_t header = bytes.size();
  bytes.resize(header + cloud.size() * 4 * static_cast<size_t>(fields));
  char* p = bytes.data() + header;
  for (size_t i = 0; i < cloud.size(); ++i) {
    std::memcpy(p, cloud.xyz_m[i].data(), 12);
    p += 12;
    if (with_i) std::memcpy(p, &cloud.intensity[i], 4), p += 4;
    if (with_t) std::memcpy(p, &cloud.t_s[i], 4), p += 4;
  }
  return storage::WriteFileAtomic(path, bytes);
}

}  // namespace hazmap::ingest
