#include <gtest/gtest.h>
#include <sqlite3.h>

#include <random>

#include "storage/catalog.h"
#include "storage/files.h"
#include "storage/point_grid.h"
#include "storage/sqlite.h"
#include "tests/support/test_support.h"

namespace hazmap::storage {
namespace {

using hazmap::test::TempDir;

SessionRecord Session(const std::string& id) {
  SessionRecord s;
  s.id = id;
  s.ship = "MS Test";
  s.name = "walk-" + id;
  s.state = storage::SessionState::kProcessing;
  s.frame_count = 2;
  s.raw_bytes = 100;
  s.upload_id = id;
  return s;
}

std::vector<FrameRecord> Frames() {
  std::vector<FrameRecord> f(2);
  for (uint32_t i = 0; i < 2; ++i) {
    f[i].index = i;
    f[i].path = "lidar/00000" + std::to_string(i) + ".pcd";
    f[i].pose.stamp_s = 10.0 + i;
    f[i].pose.T_world_lidar =
        Eigen::Translation3d(i, 2, 3) * Eigen::AngleAxisd(0.3 * i, Eigen::Vector3d::UnitZ());
  }
  return f;
}

void CatalogLifecycle(Catalog& c) {
  ASSERT_EQ(*c.SchemaVersion(), Catalog::kSchemaVersion);
  UploadRecord u{"u1", "digest", "open",
                 "",   "",       {{"session.json", 10, std::string(64, 'a'), false}}};
  ASSERT_TRUE(c.CreateUpload(u).ok());
  auto found = c.FindOpenUpload("digest");
  ASSERT_TRUE(found.ok() && found->has_value());
  EXPECT_EQ((*found)->files.size(), 1u);
  ASSERT_TRUE(c.SetUploadFileComplete("u1", "session.json", true).ok());
  EXPECT_TRUE(c.GetUpload("u1")->files[0].complete);

  JobRecord job;
  job.id = "j1";
  job.kind = "process";
  job.options_json = "{}";
  ASSERT_TRUE(c.CommitSession(Session("u1"), Frames(), job).ok());
  EXPECT_EQ(c.GetUpload("u1")->state, "committed");
  EXPECT_FALSE(c.FindOpenUpload("digest")->has_value());
  // The same session twice is refused and changes nothing.
  JobRecord job2 = job;
  job2.id = "j2";
  EXPECT_FALSE(c.CommitSession(Session("u1"), Frames(), job2).ok());
  EXPECT_EQ(c.GetJob("j2").status().code(), StatusCode::kNotFound);

  auto frames = c.ListFrames("u1");
  ASSERT_TRUE(frames.ok());
  ASSERT_EQ(frames->size(), 2u);
  EXPECT_NEAR((*frames)[1].pose.T_world_lidar.translation().x(), 1.0, 1e-12);
  EXPECT_TRUE((*frames)[1].pose.T_world_lidar.isApprox(Frames()[1].pose.T_world_lidar, 1e-12));

  EXPECT_EQ(*c.CountJobs(storage::JobState::kQueued), 1);
  JobRecord j = *c.GetJob("j1");
  j.state = storage::JobState::kRunning;
  j.fraction = 0.5;
  j.stage = "accumulate";
  ASSERT_TRUE(c.UpdateJob(j).ok());
  EXPECT_EQ(c.ListJobs(storage::JobState::kRunning)->size(), 1u);
  EXPECT_DOUBLE_EQ(c.GetJob("j1")->fraction, 0.5);

  MapRecord m;
  m.session_id = "u1";
  m.point_count = 42;
  m.voxel_size_m = 0.02;
  m.attributes = {"intensity"};
  m.file = "map/points.vdb";
  ASSERT_TRUE(c.PutMap(m).ok());
  EXPECT_EQ((*c.GetMap("u1"))->attributes, std::vector<std::string>{"intensity"});

  gas::GasHotspot h;
  h.species = "CH4_ppm";
  h.threshold = 7.5;
  h.peak_value = 120;
  h.source_m = {1, 2, 1.2};
  h.source_uncertainty_m = 0.3;
  h.lo_m = {0, 1, 0.5};
  h.hi_m = {2, 3, 2};
  h.volume_m3 = 1.25;
  h.cell_count = 80;
  h.readings = {4, 5, 9};
  h.confidence = 0.97;
  gas::GasHotspot weaker = h;
  weaker.peak_value = 30;
  gas::GasHotspot h2 = h;
  h2.species = "H2_ppm";
  ASSERT_TRUE(c.PutGasHotspots("u1", {h, weaker, h2}).ok());
  auto ch4 = c.ListGasHotspots("u1", "CH4_ppm");
  ASSERT_TRUE(ch4.ok()) << ch4.status().ToString();
  ASSERT_EQ(ch4->size(), 2u);
  EXPECT_EQ((*ch4)[0].peak_value, 120);
  EXPECT_EQ((*ch4)[1].peak_value, 30) << "hottest first";
  EXPECT_EQ((*ch4)[0].readings, h.readings);
  EXPECT_EQ((*ch4)[0].source_m, h.source_m);
  EXPECT_EQ((*ch4)[0].hi_m, h.hi_m);
  EXPECT_EQ((*ch4)[0].cell_count, 80u);
  EXPECT_EQ(c.ListGasHotspots("u1", "")->size(), 3u);
  ASSERT_TRUE(c.PutGasHotspots("u1", {h2}).ok());
  EXPECT_EQ(c.ListGasHotspots("u1", "")->size(), 1u) << "a new run replaces the rows";

  // Delete cascades to frames, poses, jobs, maps and gas hotspots.
  ASSERT_TRUE(c.DeleteSession("u1").ok());
  EXPECT_EQ(c.GetJob("j1").status().code(), StatusCode::kNotFound);
  EXPECT_FALSE(c.GetMap("u1")->has_value());
  EXPECT_TRUE(c.ListFrames("u1")->empty());
  EXPECT_TRUE(c.ListGasHotspots("u1", "")->empty());
  EXPECT_EQ(c.DeleteSession("u1").code(), StatusCode::kNotFound);
  EXPECT_EQ(*c.IntegrityCheck(), "ok");
}

TEST(Catalog, LifecycleInMemory) {
  auto c = Catalog::Open(":memory:");
  ASSERT_TRUE(c.ok()) << c.status().ToString();
  CatalogLifecycle(**c);
}

TEST(Catalog, LifecycleOnFileUsesWalAndSurvivesReopen) {
  TempDir dir;
  const std::string path = (dir.path() / "catalog.sqlite").string();
  {
    auto c = Catalog::Open(path);
    ASSERT_TRUE(c.ok());
    CatalogLifecycle(**c);
    UploadRecord u{"u9", "d9", "open", "", "", {}};
    ASSERT_TRUE((*c)->CreateUpload(u).ok());
  }
  auto db = sqlite::Database::Open(path);
  ASSERT_TRUE(db.ok());
  EXPECT_EQ(*db->QueryText("PRAGMA journal_mode"), "wal");
  EXPECT_EQ(*db->QueryText("PRAGMA foreign_keys"), "1");
  auto c = Catalog::Open(path);  // migration is idempotent
  ASSERT_TRUE(c.ok());
  EXPECT_EQ((*c)->GetUpload("u9")->state, "open");
}

TEST(Catalog, RefusesNewerSchema) {
  TempDir dir;
  const std::string path = (dir.path() / "catalog.sqlite").string();
  ASSERT_TRUE(Catalog::Open(path).ok());
  {
    auto db = sqlite::Database::Open(path);
    ASSERT_TRUE(db->Exec("UPDATE schema_version SET version = 99").ok());
  }
  auto c = Catalog::Open(path);
  ASSERT_FALSE(c.ok());
  EXPECT_EQ(c.status().code(), StatusCode::kFailedPrecondition);
}

TEST(Catalog, AVersionOneCatalogMigratesAndKeepsItsRows) {
  TempDir dir;
  const std::string path = (dir.path() / "catalog.sqlite").string();
  {
    auto c = Catalog::Open(path);
    ASSERT_TRUE(c.ok());
    UploadRecord u{"u7", "d7", "open", "", "", {}};
    ASSERT_TRUE((*c)->CreateUpload(u).ok());
  }
  {
    auto db = sqlite::Database::Open(path);
    ASSERT_TRUE(db->Exec("DROP TABLE gas_hotspots").ok());
    ASSERT_TRUE(db->Exec("DROP TABLE label_instances").ok());
    ASSERT_TRUE(db->Exec("DROP TABLE instance_evidence").ok());
    ASSERT_TRUE(db->Exec("DROP TABLE deck_compartments").ok());
    ASSERT_TRUE(db->Exec("DROP TABLE deck_openings").ok());
    for (const char* t :
         {"ihm_links", "ihm_items", "ihm_documents", "session_registrations", "ship_compartments",
          "ship_reference_points", "ship_decks", "ship_frame_spacing"})
      ASSERT_TRUE(db->Exec(std::string("DROP TABLE ") + t).ok()) << t;
    ASSERT_TRUE(db->Exec("ALTER TABLE ships DROP COLUMN frame0_x_m").ok());
    ASSERT_TRUE(db->Exec("ALTER TABLE ships DROP COLUMN top_deck_height_m").ok());
    ASSERT_TRUE(db->Exec("UPDATE schema_version SET version = 1").ok());
  }
  auto c = Catalog::Open(path);
  ASSERT_TRUE(c.ok()) << c.status().ToString();
  EXPECT_EQ(*(*c)->SchemaVersion(), Catalog::kSchemaVersion);
  EXPECT_EQ((*c)->GetUpload("u7")->state, "open");
  EXPECT_TRUE((*c)->ListGasHotspots("none", "")->empty());
  EXPECT_TRUE((*c)->ListLabelInstances("none", 0)->empty());
  EXPECT_TRUE((*c)->ListDecks("none")->empty());
  EXPECT_TRUE((*c)->ListIhmItems("none")->empty());
}

TEST(Catalog, DecksKeepTheirCompartmentsAndOpeningsPerFloor) {
  TempDir dir;
  auto c = Catalog::Open((dir.path() / "catalog.sqlite").string());
  ASSERT_TRUE(c.ok());
  UploadRecord u{"sess", "d", "open", "", "", {}};
  ASSERT_TRUE((*c)->CreateUpload(u).ok());
  JobRecord job;
  job.id = "j1";
  job.kind = "process";
  job.options_json = "{}";
  ASSERT_TRUE((*c)->CommitSession(Session("sess"), Frames(), job).ok());
  planning::DeckCompartments deck;
  deck.compartments = {{1, 20.5, {0, 0}, {5, 4}, {2.5, 2}, 1.9},
                       {2, 12.0, {5, 0}, {8, 4}, {6.5, 2}, 1.4}};
  deck.openings = {{1, {5, 2}, 0.8, 1, 2}};
  ASSERT_TRUE((*c)->PutDeck("sess", 0.0, deck).ok());
  ASSERT_TRUE((*c)->PutDeck("sess", 3.0, deck).ok());
  deck.openings.clear();
  ASSERT_TRUE((*c)->PutDeck("sess", 3.0, deck).ok()) << "a deck's rows are replaced";
  Result<std::vector<DeckRecord>> decks = (*c)->ListDecks("sess");
  ASSERT_TRUE(decks.ok());
  ASSERT_EQ(decks->size(), 2u);
  EXPECT_EQ((*decks)[0].floor_z_m, 0.0);
  ASSERT_EQ((*decks)[0].deck.compartments.size(), 2u);
  EXPECT_EQ((*decks)[0].deck.compartments[1].area_m2, 12.0);
  ASSERT_EQ((*decks)[0].deck.openings.size(), 1u);
  EXPECT_EQ((*decks)[0].deck.openings[0].width_m, 0.8);
  EXPECT_EQ((*decks)[0].deck.openings[0].to, 2u);
  EXPECT_TRUE((*decks)[1].deck.openings.empty());
}

// The ship's frame, compartments, registrations, IHM items and links.
TEST(Catalog, ShipFramesIhmItemsAndLinksPersist) {
  TempDir dir;
  const std::string path = (dir.path() / "catalog.sqlite").string();
  {
    auto c = Catalog::Open(path);
    ASSERT_TRUE(c.ok());
    ASSERT_TRUE((*c)->CreateUpload({"sess", "d", "open", "", "", {}}).ok());
    JobRecord job;
    job.id = "j1";
    job.kind = "process";
    job.options_json = "{}";
    ASSERT_TRUE((*c)->CommitSession(Session("sess"), Frames(), job).ok());
    EXPECT_FALSE((*c)->GetShipDefinition("MS Test")->has_value()) << "no frame defined yet";

    ihm::ShipDefinition d;
    d.name = "MS Test";
    Result<ihm::ShipFrame> f = ihm::ShipFrame::Make(
        0, {{0, 0.6}, {20, 0.7}}, {{"tank top", {"TT"}, 1.2}, {"2nd deck", {}, 4.2}});
    ASSERT_TRUE(f.ok());
    d.frame = *f;
    d.compartments = {
        {0, "Engine room", "tank top", {{3, -5}, {8, -5}, {8, 5}, {3, 5}}, 1.2, 4.1, "drawing"},
        {0, "Mess", "2nd deck", {{3, -5}, {8, -5}, {8, 5}}, 4.2, 7.1, "drawing"}};
    ihm::ReferencePoint mark;
    mark.name = "corner";
    mark.ship_m = {3, 5, 1.2};
    d.reference_points = {mark};
    ASSERT_TRUE((*c)->PutShipDefinition(d).ok());
    auto got = (*c)->GetShipDefinition("MS Test");
    ASSERT_TRUE(got.ok() && got->has_value());
    ASSERT_EQ((**got).compartments.size(), 2u);
    const int64_t engine_room = (**got).compartments[0].id;
    EXPECT_EQ((**got).compartments[1].xy_m[2], Eigen::Vector2d(8, 5));
    EXPECT_NEAR((**got).frame.FrameX(25), 15.5, 1e-12);
    EXPECT_EQ((**got).frame.decks()[0].aliases, std::vector<std::string>{"TT"});
    // Drawn again without the mess: the engine room keeps its id, the mess goes.
    d.compartments.pop_back();
    ASSERT_TRUE((*c)->PutShipDefinition(d).ok());
    got = (*c)->GetShipDefinition("MS Test");
    ASSERT_EQ((**got).compartments.size(), 1u);
    EXPECT_EQ((**got).compartments[0].id, engine_room);
    ihm::ShipCompartment named = d.compartments[0];
    named.name = "Pump room";
    named.source = "planning";
    Result<ihm::ShipCompartment> put = (*c)->PutCompartment("MS Test", named);
    ASSERT_TRUE(put.ok()) << put.status().ToString();
    EXPECT_GT(put->id, engine_room);

    RegistrationRecord reg;
    reg.session_id = "sess";
    reg.T_ship_map =
        Eigen::Translation3d(3, 0, 1.2) * Eigen::AngleAxisd(0.1, Eigen::Vector3d::UnitZ());
    reg.method = "points";
    reg.points = 4;
    reg.rms_m = 0.01;
    reg.registered_by = "tester";
    ASSERT_TRUE((*c)->PutRegistration(reg).ok());

    ihm::IhmItem item;
    item.row = 2;
    item.part = "I-2";
    item.name = "Pipe insulation";
    item.location = "Engine room";
    item.material_text = "Asbestos";
    item.material = "asbestos";
    item.quantity = 3.5;
    ihm::IhmItem other = item;
    other.row = 3;
    other.quantity.reset();
    IhmDocumentRecord doc;
    doc.name = "ihm.csv";
    doc.format = "csv";
    doc.rows = 2;
    doc.imported_by = "tester";
    Result<int64_t> doc_id = (*c)->AddIhmDocument("MS Test", doc, {item, other});
    ASSERT_TRUE(doc_id.ok()) << doc_id.status().ToString();
    Result<std::vector<ihm::IhmItem>> items = (*c)->ListIhmItems("MS Test");
    ASSERT_TRUE(items.ok());
    ASSERT_EQ(items->size(), 2u);
    EXPECT_EQ((*items)[0].document_id, *doc_id);
    EXPECT_EQ(*(*items)[0].quantity, 3.5);
    EXPECT_FALSE((*items)[1].quantity.has_value());
    EXPECT_EQ((*c)->ListIhmDocuments("MS Test")->at(0).items, 2u);

    IhmLinkRecord link;
    link.item_id = (*items)[0].id;
    link.kind = "instance";
    link.session_id = "sess";
    link.target = 7;
    link.method = "rule";
    link.rule = "asbestos~insulation";
    link.linked_by = "rule";
    Result<int64_t> id = (*c)->PutLink(link, true);
    ASSERT_TRUE(id.ok() && *id > 0) << id.status().ToString();
    ASSERT_TRUE(
        (*c)->SetLinkState(*id, storage::LinkState::kRejected, "expert", "it is mineral wool")
            .ok());
    EXPECT_EQ(*(*c)->PutLink(link, true), 0) << "a rule does not revive a rejected link";
    EXPECT_EQ((*c)->SetLinkState(999, storage::LinkState::kActive, "x", "").code(),
              StatusCode::kNotFound);
    IhmLinkRecord place;
    place.item_id = (*items)[1].id;
    place.kind = "compartment";
    place.target = engine_room;
    place.method = "hand";
    place.linked_by = "expert";
    ASSERT_TRUE((*c)->PutLink(place, false).ok());
  }
  // Reopened: all there; deleting the session takes its registration and links.
  auto c = Catalog::Open(path);
  ASSERT_TRUE(c.ok());
  Result<std::optional<RegistrationRecord>> reg = (*c)->GetRegistration("sess");
  ASSERT_TRUE(reg.ok() && reg->has_value());
  EXPECT_TRUE((**reg).T_ship_map.isApprox(Eigen::Translation3d(3, 0, 1.2) *
                                          Eigen::AngleAxisd(0.1, Eigen::Vector3d::UnitZ())));
  EXPECT_EQ((**reg).registered_by, "tester");
  Result<std::vector<IhmLinkRecord>> links = (*c)->ListLinks("MS Test");
  ASSERT_TRUE(links.ok());
  ASSERT_EQ(links->size(), 2u);
  EXPECT_EQ((*links)[0].state, storage::LinkState::kRejected);
  EXPECT_EQ((*links)[0].method, "hand");
  EXPECT_EQ((*links)[0].linked_by, "expert");
  EXPECT_EQ((*links)[0].note, "it is mineral wool");
  ASSERT_TRUE((*c)->DeleteSession("sess").ok());
  EXPECT_FALSE((*c)->GetRegistration("sess")->has_value());
  links = (*c)->ListLinks("MS Test");
  ASSERT_EQ(links->size(), 1u) << "the compartment link has no session";
  EXPECT_EQ((*links)[0].kind, "compartment");
  EXPECT_EQ((*c)->ListIhmItems("MS Test")->size(), 2u) << "the IHM outlives the scans";
}

TEST(Sqlite, TransactionRollsBackUnlessCommitted) {
  auto db = sqlite::Database::Open(":memory:");
  ASSERT_TRUE(db->Exec("CREATE TABLE t (x INTEGER)").ok());
  {
    sqlite::Transaction tx(*db);
    ASSERT_TRUE(db->Exec("INSERT INTO t VALUES (1)").ok());
  }
  EXPECT_EQ(*db->QueryText("SELECT COUNT(*) FROM t"), "0");
  {
    sqlite::Transaction tx(*db);
    ASSERT_TRUE(db->Exec("INSERT INTO t VALUES (1)").ok());
    ASSERT_TRUE(tx.Commit().ok());
  }
  EXPECT_EQ(*db->QueryText("SELECT COUNT(*) FROM t"), "1");
  EXPECT_FALSE(db->Exec("INSERT INTO nope VALUES (1)").ok());
}

TEST(Files, AtomicWriteLeavesNoTemporaries) {
  TempDir dir;
  const auto p = dir.path() / "a.txt";
  ASSERT_TRUE(WriteFileAtomic(p, "one").ok());
  ASSERT_TRUE(WriteFileAtomic(p, "two").ok());
  EXPECT_EQ(test::ReadFile(p), "two");
  size_t n = 0;
  for (auto& e : std::filesystem::directory_iterator(dir.path())) n += e.is_regular_file();
  EXPECT_EQ(n, 1u);
  const Status failed =
      WriteFileAtomicWith(dir.path() / "b.txt", [](const std::filesystem::path& tmp) {
        test::WriteFile(tmp, "partial");
        return Internal("writer failed");
      });
  EXPECT_FALSE(failed.ok());
  EXPECT_FALSE(std::filesystem::exists(dir.path() / "b.txt"));
  n = 0;
  for (auto& e : std::filesystem::directory_iterator(dir.path())) n += e.is_regular_file();
  EXPECT_EQ(n, 1u);
}

TEST(PointGrid, RoundTripAndRegionQueriesMatchBruteForce) {
  TempDir dir;
  PointCloud cloud;
  std::mt19937 rng(11);
  std::uniform_real_distribution<float> u(-20, 20);
  for (int i = 0; i < 60000; ++i) {
    cloud.xyz_m.emplace_back(u(rng), u(rng), 0.25f * u(rng));
    cloud.intensity.push_back(static_cast<float>(i));
    cloud.normal.push_back(Eigen::Vector3f(u(rng), u(rng), u(rng)).normalized());
    cloud.rgb.push_back({uint8_t(i), uint8_t(i >> 8), uint8_t(255 - i % 256)});
    cloud.label.push_back(uint16_t(i % 23));
    cloud.label_confidence.push_back(float(i % 100) / 100.f);
  }
  const auto path = dir.path() / "points.vdb";
  ASSERT_TRUE(
      WritePointGrid(path, cloud, {.grid_voxel_size_m = 0.5, .source_voxel_size_m = 0.02}).ok());
  auto grid = PointGrid::Open(path);
  ASSERT_TRUE(grid.ok()) << grid.status().ToString();
  EXPECT_EQ((*grid)->point_count(), cloud.size());
  EXPECT_EQ((*grid)->attributes(),
            (std::vector<std::string>{"intensity", "label", "label_confidence", "normal", "rgb"}));
  EXPECT_DOUBLE_EQ((*grid)->source_voxel_size_m(), 0.02);

  const Eigen::Quaterniond q(Eigen::AngleAxisd(0.5, Eigen::Vector3d::UnitZ()));
  std::vector<Region> regions = {*Region::FromAxisAligned({{-3, -4, -1}, {7.5, 2, 3}}),
                                 *Region::FromAxisAligned({{-100, -100, -100}, {100, 100, 100}}),
                                 *Region::FromAxisAligned({{50, 50, 50}, {60, 60, 60}}),
                                 *Region::FromOriented({{2, 1, 0}, {6, 3, 2}, q})};
  for (const Region& r : regions) {
    uint64_t expected = 0;
    for (const auto& p : cloud.xyz_m) expected += r.Contains(p.cast<double>());
    EXPECT_EQ((*grid)->CountInRegion(r), expected);
    uint64_t visited = 0;
    (*grid)->VisitRegion(r, 1000, UINT64_MAX, [&](const PointCloud& chunk) {
      EXPECT_LE(chunk.size(), 1000u);
      EXPECT_EQ(chunk.intensity.size(), chunk.size());
      EXPECT_EQ(chunk.normal.size(), chunk.size());
      for (size_t i = 0; i < chunk.size(); ++i) {
        // intensity i identifies the source point: positions survive to float precision
        const auto& src = cloud.xyz_m[static_cast<size_t>(chunk.intensity[i])];
        EXPECT_LT((src - chunk.xyz_m[i]).norm(), 1e-5f);
        // normals in 16 bits: within 2 degrees
        const auto& n = cloud.normal[static_cast<size_t>(chunk.intensity[i])];
        EXPECT_GT(n.dot(chunk.normal[i]), std::cos(2.0 * M_PI / 180));
        const size_t k = static_cast<size_t>(chunk.intensity[i]);
        EXPECT_EQ(chunk.rgb[i], cloud.rgb[k]);
        EXPECT_EQ(chunk.label[i], cloud.label[k]);
        EXPECT_EQ(chunk.label_confidence[i], cloud.label_confidence[k]);
      }
      visited += chunk.size();
      return true;
    });
    EXPECT_EQ(visited, expected);
  }
  uint64_t limited = 0;
  (*grid)->VisitRegion(regions[1], 700, 1500, [&](const PointCloud& c) {
    limited += c.size();
    return true;
  });
  EXPECT_EQ(limited, 1500u);
}

TEST(PointGrid, CorruptFileIsDataLoss) {
  TempDir dir;
  test::WriteFile(dir.path() / "bad.vdb", "not a vdb file at all");
  auto grid = PointGrid::Open(dir.path() / "bad.vdb");
  ASSERT_FALSE(grid.ok());
  EXPECT_EQ(grid.status().code(), StatusCode::kDataLoss);
}

TEST(States, NamesRoundTripAndMatchTheSchema) {
  for (JobState s : {JobState::kQueued, JobState::kRunning, JobState::kSucceeded, JobState::kFailed,
                     JobState::kCancelled})
    EXPECT_EQ(ParseJobState(StateName(s)), s);
  for (SessionState s : {SessionState::kProcessing, SessionState::kReady, SessionState::kFailed})
    EXPECT_EQ(ParseSessionState(StateName(s)), s);
  for (LinkState s : {LinkState::kActive, LinkState::kRejected})
    EXPECT_EQ(ParseLinkState(StateName(s)), s);
  EXPECT_FALSE(ParseJobState("done").has_value());
  EXPECT_STREQ(StateName(JobState::kCancelled), "cancelled");
  EXPECT_TRUE(IsTerminal(JobState::kFailed));
  EXPECT_FALSE(IsTerminal(JobState::kRunning));
}

}  // namespace
}  // namespace hazmap::storage
