// libFuzzer target over every reader of what uploads and IHM imports carry.
// The first byte picks the reader, the rest is the file's text. A reader may
// refuse its input, never throw, abort or read out of bounds. Built with
// -DHAZMAP_BUILD_FUZZ=ON under clang; tests/fuzz/run.sh makes the seeds and
// runs it (README, "Fuzzing").
#include <unistd.h>

#include <cstdint>
#include <fstream>
#include <iterator>
#include <map>
#include <string>

#include "ingest/camera.h"
#include "ingest/gas.h"
#include "ingest/ihm_file.h"
#include "ingest/imu.h"
#include "ingest/pcd.h"
#include "ingest/session.h"
#include "processing/ihm/ihm_location.h"

namespace {

using namespace hazmap;
using namespace hazmap::ingest;

// Two decks, two compartments, two frame spacings: enough for every branch of
// the location parser.
const ihm::ShipDefinition& Ship() {
  static const ihm::ShipDefinition ship = ParseShipDefinition(R"({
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

// `text` as a file of this process's, for the readers that want one.
std::string AsFile(const std::string& text, const char* extension) {
  const std::string path = "/tmp/hazmap_fuzz_" + std::to_string(getpid()) + extension;
  std::ofstream(path, std::ios::binary) << text;
  return path;
}

// The readers, by the input's first byte (tests/fuzz/run.sh seeds by these numbers).
using Reader = void (*)(const std::string& text);
const Reader kReaders[] = {
    [](const std::string& t) { (void)ParseSessionJson(t, "session.json"); },             // 0
    [](const std::string& t) { (void)ValidateCalibrationJson(t, "calibration.json"); },  // 1
    [](const std::string& t) { (void)ParseLidarFov(t, "calibration.json"); },            // 2
    [](const std::string& t) { (void)ParseTumTrajectory(t, "trajectory.txt"); },         // 3
    [](const std::string& t) { (void)ParseImuCsv(t, "imu.csv"); },                       // 4
    [](const std::string& t) {                                                           // 5
      static const std::map<std::string, std::string> columns = {
          {"CH4_ppm", "ppm"}, {"H2_ppm", "ppm"}, {"temperature_C", "C"}, {"humidity_pct", "%"}};
      (void)ParseGasCsv(t, "gas.csv", columns);
    },
    [](const std::string& t) { (void)ParseGasCalibration(t, "calibration.json"); },  // 6
    [](const std::string& t) { (void)ParseCameraModel(t, "calibration.json"); },     // 7
    [](const std::string& t) { (void)ParseIhmCsv(t); },                              // 8
    [](const std::string& t) { (void)ParseIhmJson(t); },                             // 9
    [](const std::string& t) { (void)ParseShipDefinition(t); },                      // 10
    [](const std::string& t) {  // 11: PCD, through PCL's reader, which wants a file
      const std::string path = AsFile(t, ".pcd");
      if (ReadPcdHeader(path, "lidar/000000.pcd").ok()) (void)ReadPcd(path, "lidar/000000.pcd");
    },
    [](const std::string& t) {  // 12
      (void)ihm::ResolveLocation(t, Ship().frame, Ship().compartments);
    },
    [](const std::string& t) { (void)ValidateRelativePath(t); },  // 13
    [](const std::string& t) {                                    // 14: PNG and JPEG headers
      (void)ReadImageSize(AsFile(t, ".img"), "camera/000000.png");
    },
};

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size < 1) return 0;
  kReaders[data[0] % std::size(kReaders)](
      std::string(reinterpret_cast<const char*>(data + 1), size - 1));
  return 0;
}
