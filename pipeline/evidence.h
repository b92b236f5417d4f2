// Evidence: the images that saw a set of label voxels, where in each image
// they fall and what the image's mask said there. The voxels' best views come
// from fusion (LabelMap::views); the masks are read from the session. No RPC.
#pragma once

#include <filesystem>
#include <vector>

#include "ingest/camera.h"
#include "processing/camera.h"
#include "processing/label_map.h"
#include "processing/status.h"
#include "storage/catalog.h"

namespace hazmap::pipeline {

// A session's camera and images placed on its (refined) trajectory.
struct SessionCameras {
  CameraModel camera;
  std::vector<ingest::CameraFrame> frames;        // camera/stamps.csv rows
  std::vector<Eigen::Isometry3d> T_world_camera;  // per frame
};
// INVALID_ARGUMENT when the session has no camera.
Result<SessionCameras> LoadSessionCameras(const std::filesystem::path& raw_dir,
                                          const std::vector<storage::FrameRecord>& frames,
                                          const std::filesystem::path& map_dir);

struct EvidenceOptions {
  size_t max_images = 8;  // per selection, the images that saw most of its voxels
};

// For each selection (indices into map.voxels): the images, most voxels first.
Result<std::vector<std::vector<ImageEvidence>>> CollectEvidence(
    const std::filesystem::path& raw_dir, const SessionCameras& cameras, const LabelMap& map,
    const std::vector<std::vector<uint32_t>>& selections, const EvidenceOptions& options,
    const Interrupter& interrupter);

}  // namespace hazmap::pipeline
