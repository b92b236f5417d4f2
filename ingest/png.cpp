#include "ingest/png.h"

#include <opencv2/imgcodecs.hpp>
#include <vector>

#include "storage/files.h"

namespace hazmap::ingest {

Status WritePng(const std::filesystem::path& path, int width, int height, PngPixels format,
                const void* pixels) {
  const int type = format == PngPixels::kBgr8    ? CV_8UC3
                   : format == PngPixels::kGray8 ? CV_8UC1
                                                 : CV_16UC1;
  const cv::Mat image(height, width, type, const_cast<void*>(pixels));
  std::vector<uint8_t> bytes;
  if (!cv::imencode(".png", image, bytes))
    return Internal("PNG encoding failed for " + path.string());
  return storage::WriteFileAtomic(
      path, std::string_view(reinterpret_cast<const char*>(bytes.data()), bytes.size()));
}

}  // namespace hazmap::ingest
