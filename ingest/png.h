// PNG files for the camera and label layers of sessions (OpenCV stays in png.cpp).
#pragma once

#include <filesystem>

#include "processing/core/status.h"

namespace hazmap::ingest {

enum class PngPixels { kBgr8, kGray8, kGray16 };

// Encodes width x height pixels (rows contiguous, no padding) and writes the
// file atomically.
Status WritePng(const std::filesystem::path& path, int width, int height, PngPixels format,
                const void* pixels);

}  // namespace hazmap::ingest
