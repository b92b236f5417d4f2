// Writers of complete format-v1 sessions: importers of real recordings and a
// small hand-made sample for the quickstart and tests.
#pragma once

#include <cstdint>
#include <filesystem>

#include "processing/status.h"
#include "processing/types.h"

namespace hazmap::ingest {

// Converts BALM's benchmark_realworld layout (fullN.pcd frames in the sensor
// frame, alidarPose.csv with one 4x4 world <- sensor block per frame, stamp in
// the last row) into a session at `out_dir` (created; must not exist).
Status ImportBalm(const std::filesystem::path& balm_dir, const std::filesystem::path& out_dir,
                  const Interrupter& interrupter = {});

struct SampleSessionOptions {
  uint32_t frames = 6;
  uint32_t rings = 32;           // elevation samples over -7..+52 deg (MID-360 field of view)
  uint32_t azimuth_steps = 720;  // samples per ring over 360 deg
  double range_noise_m = 0.01;   // Gaussian sigma
  uint64_t seed = 1;
};

// A hand-made scene: an 8 x 5 x 3 m room with a 1 m pillar, scanned from a
// short straight walk. Deterministic for a seed.
Status WriteSampleSession(const std::filesystem::path& out_dir,
                          const SampleSessionOptions& options);

}  // namespace hazmap::ingest
