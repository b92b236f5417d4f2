// Evidence: the images that saw a set of label voxels, where in each image
// they fall and what the image's mask said there. The voxels' best views come
// from fusion (LabelMap::views); the masks are read from the session. No RPC.
#pragma once

#include <filesystem>
#include <vector>

#include "pipeline/visible_points.h"
#include "processing/core/status.h"
#include "processing/fusion/label_map.h"
#include "storage/catalog.h"

namespace hazmap::pipeline {

struct EvidenceOptions {
  size_t max_images = 8;  // per selection, the images that saw most of its voxels
};

// For each selection (indices into map.voxels): the images, most voxels first.
Result<std::vector<std::vector<fusion::ImageEvidence>>> CollectEvidence(
    const std::filesystem::path& raw_dir, const SessionCameras& cameras,
    const fusion::LabelMap& map, const std::vector<std::vector<uint32_t>>& selections,
    const EvidenceOptions& options, const Interrupter& interrupter);

}  // namespace hazmap::pipeline
