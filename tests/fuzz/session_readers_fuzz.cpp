// libFuzzer target over every reader of what uploads and IHM imports carry.
// The first byte picks the reader, the rest is the file's text. A reader may
// refuse its input, never throw, abort or read out of bounds. Built with
// -DHAZMAP_BUILD_FUZZ=ON under clang; tests/fuzz/run.sh makes the seeds and
// runs it (README, "Fuzzing").
#include <unistd.h>

#include <cstdint>
#include <fstream>
#include <map>
#include <string>

#include "ingest/camera.h"
#include "ingest/gas.h"
#include "ingest/ihm_file.h"
#include "ingest/imu.h"
#include "ingest/pcd.h"
#include "ingest/session.h"
#include "processing/ihm_location.h"

namespace {

using namespace hazmap;
using namespace hazmap::ingest;

// Two decks, two compartments, two frame spacings: enough for every branch of
// the location parser.
const ShipDefinition& Ship() {
  static const ShipDefinition ship = ParseShipDefinition(R"({
    "ship": "fuzz", "frame0_x_m": 0, "top_deck_height_m": 3,
    "frame_spacing": [{"from_frame": -10, "spacing_m": 0.6}, {"from_frame": 20, "spacing_m": 0.7}],
    "decks": [{"name": "tank top", "aliases": ["TT"], "z_m": 1.2},
              {"name": "2nd deck", "aliases": ["deck 2"], "z_m": 4.2}],
    "compartments": [
      {"name": "Engine room", "deck": "tank top", "outline_m": [[3, -6], [10, -6], [10, 6], [3, 6]],
       "z_m": [1.2, 4.15]},
      {"name": "Cabin P2", "deck": "2nd deck", "outline_m": [[3, 0], [8, 0], [8, 6], [3, 6]],
       "z_m": [4.2, 7.1]}]})")
                                         .value();
  return ship;
}

// A file of this process's for the readers that want one.
std::string ScratchFile(const char* extension) {
  return "/tmp/hazmap_fuzz_" + std::to_string(getpid()) + extension;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size < 1) return 0;
  const std::string text(reinterpret_cast<const char*>(data + 1), size - 1);
  static const std::map<std::string, std::string> gas_columns = {
      {"CH4_ppm", "ppm"}, {"H2_ppm", "ppm"}, {"temperature_C", "C"}, {"humidity_pct", "%"}};
  switch (data[0] % 15) {
    case 0:
      (void)ParseSessionJson(text, "session.json");
      break;
    case 1:
      (void)ValidateCalibrationJson(text, "calibration.json");
      break;
    case 2:
      (void)ParseLidarFov(text, "calibration.json");
      break;
    case 3:
      (void)ParseTumTrajectory(text, "trajectory.txt");
      break;
    case 4:
      (void)ParseImuCsv(text, "imu.csv");
      break;
    case 5:
      (void)ParseGasCsv(text, "gas.csv", gas_columns);
      break;
    case 6:
      (void)ParseGasCalibration(text, "calibration.json");
      break;
    case 7:
      (void)ParseCameraModel(text, "calibration.json");
      break;
    case 8:
      (void)ParseIhmCsv(text);
      break;
    case 9:
      (void)ParseIhmJson(text);
      break;
    case 10:
      (void)ParseShipDefinition(text);
      break;
    case 11: {  // PCD goes through PCL's reader, which wants a file
      const std::string path = ScratchFile(".pcd");
      std::ofstream(path, std::ios::binary) << text;
      if (ReadPcdHeader(path, "lidar/000000.pcd").ok()) (void)ReadPcd(path, "lidar/000000.pcd");
      break;
    }
    case 14: {  // PNG and JPEG headers
      const std::string path = ScratchFile(".img");
      std::ofstream(path, std::ios::binary) << text;
      (void)ReadImageSize(path, "camera/000000.png");
      break;
    }
    case 12:
      (void)ResolveLocation(text, Ship().frame, Ship().compartments);
      break;
    case 13:
      (void)ValidateRelativePath(text);
      break;
  }
  return 0;
}
