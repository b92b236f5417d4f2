// The IHM's pieces without a server: the ship frame, location text, the
// material rules, registration, map alignment, and reading IHM files.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <random>

#include "ingest/ihm_file.h"
#include "processing/ihm/hazard_materials.h"
#include "processing/ihm/ihm_location.h"
#include "processing/ihm/ship_frame.h"
#include "processing/reconstruction/refine.h"

namespace hazmap {
namespace {

ihm::ShipFrame TwoDeckFrame() {
  Result<ihm::ShipFrame> f = ihm::ShipFrame::Make(
      0.0, {{20, 0.7}, {-10, 0.6}},
      {{"2nd deck", {"second deck", "deck 2"}, 4.2}, {"tank top", {"TT"}, 1.2}}, 3.0);
  EXPECT_TRUE(f.ok()) << f.status().ToString();
  return *f;
}

ihm::ShipCompartment Box(const std::string& name, const std::string& deck, double x0, double y0,
                         double x1, double y1, double z0, double z1) {
  ihm::ShipCompartment c;
  c.name = name;
  c.deck = deck;
  c.xy_m = {{x0, y0}, {x1, y0}, {x1, y1}, {x0, y1}};
  c.z_lo_m = z0;
  c.z_hi_m = z1;
  return c;
}

// Engine room aft on the tank top, corridors on both decks, a cabin above.
std::vector<ihm::ShipCompartment> Compartments() {
  return {Box("Engine room", "tank top", 3, -5, 8, 5, 1.2, 4.15),
          Box("Corridor", "tank top", 8, -0.8, 16, 0.8, 1.2, 4.15),
          Box("Corridor", "2nd deck", 8, -0.8, 16, 0.8, 4.2, 7.15),
          Box("Cabin P2", "2nd deck", 12, 0.85, 16, 5, 4.2, 7.15)};
}

TEST(ShipFrameTest, FramesFollowTheSpacingTableBothWays) {
  const ihm::ShipFrame f = TwoDeckFrame();
  EXPECT_DOUBLE_EQ(f.FrameX(0), 0.0);
  EXPECT_NEAR(f.FrameX(10), 6.0, 1e-12);
  EXPECT_NEAR(f.FrameX(20), 12.0, 1e-12);
  EXPECT_NEAR(f.FrameX(25), 15.5, 1e-12);
  EXPECT_NEAR(f.FrameX(-5), -3.0, 1e-12);
  EXPECT_NEAR(f.FrameX(-15), -9.0, 1e-12) << "below the first row, its spacing";
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-30, 60);
  for (int k = 0; k < 200; ++k) {
    const double frame = u(rng);
    EXPECT_NEAR(f.FrameAt(f.FrameX(frame)), frame, 1e-9);
  }
  // Decks sorted by height; bands reach the next deck, the top one by its height.
  ASSERT_EQ(f.decks().size(), 2u);
  EXPECT_EQ(f.decks()[0].name, "tank top");
  EXPECT_EQ(f.DeckBand(0), std::make_pair(1.2, 4.2));
  EXPECT_EQ(f.DeckBand(1), std::make_pair(4.2, 7.2));
  EXPECT_EQ(f.DeckAt(5.0), 1);
  EXPECT_EQ(f.DeckAt(0.5), -1);
  EXPECT_EQ(f.FindDeck("Second Deck"), 1);
  EXPECT_EQ(f.FindDeck("tt"), 0);
  EXPECT_EQ(f.FindDeck("poop deck"), -1);
}

TEST(ShipFrameTest, BadTablesAreRefusedByName) {
  Result<ihm::ShipFrame> zero = ihm::ShipFrame::Make(0, {{0, 0.0}}, {});
  ASSERT_FALSE(zero.ok());
  EXPECT_NE(zero.status().message().find("frame 0"), std::string::npos);
  EXPECT_FALSE(ihm::ShipFrame::Make(0, {{0, 0.6}, {0, 0.7}}, {}).ok());
  Result<ihm::ShipFrame> same =
      ihm::ShipFrame::Make(0, {{0, 0.6}}, {{"A", {}, 1.0}, {"B", {}, 1.0}});
  ASSERT_FALSE(same.ok());
  EXPECT_NE(same.status().message().find("same height"), std::string::npos);
  Result<ihm::ShipFrame> alias =
      ihm::ShipFrame::Make(0, {{0, 0.6}}, {{"A", {"main"}, 1.0}, {"Main", {}, 4.0}});
  ASSERT_FALSE(alias.ok());
  EXPECT_NE(alias.status().message().find("share the name"), std::string::npos);
}

TEST(IhmLocationTest, TheWaysIhmsWriteLocationsResolve) {
  const ihm::ShipFrame f = TwoDeckFrame();
  const std::vector<ihm::ShipCompartment> cs = Compartments();
  {
    // 400 digits: no double holds it (std::stod threw here once).
    const ihm::ResolvedLocation r =
        ihm::ResolveLocation("Engine room, Fr. 1" + std::string(400, '0'), f, cs);
    EXPECT_FALSE(r.place);
    EXPECT_NE(r.reason.find("out of range"), std::string::npos) << r.reason;
  }
  {
    const ihm::ResolvedLocation r = ihm::ResolveLocation(
        "Engine room, tank top, Fr. 5\xe2\x80\x93"
        "9, port side",
        f, cs);
    ASSERT_TRUE(r.place) << r.reason;
    EXPECT_EQ(r.precision, "compartment");
    EXPECT_EQ(r.parsed.compartment, 0);
    EXPECT_EQ(r.parsed.deck, 0);
    EXPECT_EQ(*r.parsed.frame_lo, 5);
    EXPECT_EQ(*r.parsed.frame_hi, 9);
    EXPECT_EQ(r.parsed.side, ihm::ShipSide::kPort);
    EXPECT_TRUE(r.parsed.unparsed.empty()) << r.parsed.unparsed[0];
    EXPECT_TRUE(r.place->Contains({4.0, 2.0, 2.0}));
    EXPECT_FALSE(r.place->Contains({4.0, -2.0, 2.0})) << "starboard";
    EXPECT_FALSE(r.place->Contains({6.0, 2.0, 2.0})) << "forward of frame 9";
    EXPECT_FALSE(r.place->Contains({2.5, 2.0, 2.0})) << "aft of the engine room";
    // Margins: across, and up into the deckhead's plating, never under the floor.
    EXPECT_TRUE(r.place->Contains({2.9, 2.0, 2.0}, 0.15, 0.05));
    EXPECT_TRUE(r.place->Contains({4.0, 2.0, 4.18}, 0.15, 0.05));
    EXPECT_FALSE(r.place->Contains({4.0, 2.0, 1.15}, 0.15, 0.05));
    EXPECT_TRUE(r.place->Contains({4.0, 2.0, 1.15}, 0.15));
  }
  {
    const ihm::ResolvedLocation r = ihm::ResolveLocation("E/R FR5-12 PS", f, cs);
    ASSERT_TRUE(r.place) << r.reason;
    EXPECT_EQ(r.parsed.compartment, 0);
    EXPECT_EQ(*r.parsed.frame_hi, 12);
    EXPECT_EQ(r.parsed.side, ihm::ShipSide::kPort);
  }
  {
    const ihm::ResolvedLocation r =
        ihm::ResolveLocation("between frames 20 and 22, second deck, SB", f, cs);
    ASSERT_TRUE(r.place) << r.reason;
    EXPECT_EQ(r.precision, "frames");
    EXPECT_EQ(r.parsed.deck, 1);
    EXPECT_TRUE(r.place->Contains({12.5, -1.0, 5.0}));
    EXPECT_FALSE(r.place->Contains({12.5, -1.0, 3.0})) << "the tank top's space";
  }
  {
    const ihm::ResolvedLocation r = ihm::ResolveLocation("Corridor, 2nd deck, C/L", f, cs);
    ASSERT_TRUE(r.place) << r.reason;
    EXPECT_EQ(r.parsed.compartment, 2);
    EXPECT_EQ(r.parsed.side, ihm::ShipSide::kCentre);
  }
  {
    const ihm::ResolvedLocation r = ihm::ResolveLocation("Corridor, Fr. 25", f, cs);
    EXPECT_FALSE(r.place);
    EXPECT_NE(r.reason.find("2 compartments"), std::string::npos) << r.reason;
  }
  {
    const ihm::ResolvedLocation r = ihm::ResolveLocation("throughout the ship", f, cs);
    ASSERT_TRUE(r.place) << r.reason;
    EXPECT_EQ(r.precision, "ship");
  }
  // Each unresolved with its reason.
  const std::pair<const char*, const char*> bad[] = {
      {"Corridor", "2 compartments"},
      {"Pump room, tank top", "'pump room' names no compartment"},
      {"Various locations", "names no compartment, deck or frame"},
      {"Cabin P2, tank top", "not on tank top"},
      {"Engine room, Fr. 40-45", "lies outside 'Engine room'"},
      {"Engine room, Fr. 3-5 and Fr. 9", "more than one frame range"},
      {"", "empty"},
  };
  for (const auto& [text, why] : bad) {
    const ihm::ResolvedLocation r = ihm::ResolveLocation(text, f, cs);
    EXPECT_FALSE(r.place) << text;
    EXPECT_NE(r.reason.find(why), std::string::npos) << text << ": " << r.reason;
  }
}

TEST(IhmLocationTest, DescribedPointsResolveToPlacesHoldingThem) {
  const ihm::ShipFrame f = TwoDeckFrame();
  const std::vector<ihm::ShipCompartment> cs = Compartments();
  std::mt19937 rng(7);
  int checked = 0;
  for (const ihm::ShipCompartment& c : cs) {
    ihm::ShipPlace p;
    p.xy_m = c.xy_m;
    const AxisAlignedBox b = p.Bounds();
    for (int k = 0; k < 40; ++k) {
      const Eigen::Vector3d q(std::uniform_real_distribution<double>(b.min_m.x(), b.max_m.x())(rng),
                              std::uniform_real_distribution<double>(b.min_m.y(), b.max_m.y())(rng),
                              std::uniform_real_distribution<double>(c.z_lo_m, c.z_hi_m)(rng));
      const std::string text = ihm::DescribeLocation(q, f, cs);
      const ihm::ResolvedLocation r = ihm::ResolveLocation(text, f, cs);
      ASSERT_TRUE(r.place) << text << ": " << r.reason;
      // One frame is +-0.5 frame around it; the side is told by |y| of 1 m.
      EXPECT_TRUE(r.place->Contains(q, 1e-9)) << text;
      EXPECT_EQ(cs[size_t(r.parsed.compartment)].name, c.name) << text;
      ++checked;
    }
  }
  EXPECT_EQ(checked, 160);
}

TEST(HazardMaterialsTest, MaterialsAreFoundAsIhmsWriteThem) {
  const std::pair<const char*, const char*> cases[] = {
      {"Asbestos (chrysotile)", "asbestos"}, {"PCBs in capacitors", "pcb"},
      {"Lead-acid batteries", "batteries"},  {"Red lead", "lead"},
      {"R-22 refrigerant", "ods"},           {"TBT anti-fouling", "organotin"},
      {"Oily sludge", "oily_waste"},         {"mercury", "mercury"}};
  for (const auto& [text, key] : cases) {
    const ihm::HazardMaterial* m = ihm::FindMaterial(text);
    ASSERT_NE(m, nullptr) << text;
    EXPECT_EQ(m->key, key) << text;
  }
  EXPECT_EQ(ihm::FindMaterial("unobtainium"), nullptr);
  EXPECT_EQ(ihm::FindMaterial(""), nullptr);
  EXPECT_TRUE(ihm::IsSuspectClass("insulation"));
  EXPECT_FALSE(ihm::IsSuspectClass("bulkhead"));
  for (const std::string& c : ihm::HazardSightingClasses())
    EXPECT_TRUE(ihm::IsSuspectClass(c)) << c;
}

TEST(RegistrationTest, PointsGiveTheRigidMotionAndBadPointsAreNamed) {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = Eigen::AngleAxisd(0.3, Eigen::Vector3d(0.1, 0.2, 1).normalized()).toRotationMatrix();
  T.translation() = Eigen::Vector3d(3.0, -1.5, 1.2);
  std::mt19937 rng(5);
  std::normal_distribution<double> noise(0, 0.005);
  std::vector<ihm::ReferencePoint> pts;
  for (const Eigen::Vector3d& p :
       {Eigen::Vector3d(0, 0, 0), Eigen::Vector3d(5, 0, 0), Eigen::Vector3d(5, 8, 0),
        Eigen::Vector3d(0, 8, 2.9), Eigen::Vector3d(2, 3, 1)}) {
    ihm::ReferencePoint r;
    r.name = "mark " + std::to_string(pts.size());
    r.map_m = p;
    r.ship_m = T * p + Eigen::Vector3d(noise(rng), noise(rng), noise(rng));
    pts.push_back(r);
  }
  Result<ihm::Registration> fit = ihm::RegisterByPoints(pts);
  ASSERT_TRUE(fit.ok()) << fit.status().ToString();
  EXPECT_LT((fit->T_ship_map.translation() - T.translation()).norm(), 0.02);
  EXPECT_LT(Eigen::AngleAxisd(fit->T_ship_map.linear() * T.linear().transpose()).angle(), 0.004);
  EXPECT_LT(fit->rms_m, 0.02);
  EXPECT_EQ(fit->residuals_m.size(), 5u);

  std::vector<ihm::ReferencePoint> wrong = pts;
  wrong[2].ship_m += Eigen::Vector3d(1.0, 0, 0);
  Result<ihm::Registration> bad = ihm::RegisterByPoints(wrong);
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.status().message().find("'mark 2'"), std::string::npos) << bad.status().message();

  std::vector<ihm::ReferencePoint> line;
  for (int k = 0; k < 4; ++k) {
    ihm::ReferencePoint r;
    r.name = "l" + std::to_string(k);
    r.map_m = Eigen::Vector3d(k, 0, 0);
    r.ship_m = T * r.map_m;
    line.push_back(r);
  }
  Result<ihm::Registration> collinear = ihm::RegisterByPoints(line);
  ASSERT_FALSE(collinear.ok());
  EXPECT_NE(collinear.status().message().find("line"), std::string::npos);
  EXPECT_FALSE(ihm::RegisterByPoints({pts[0], pts[1]}).ok());
}

// A room's walls, floor and some fittings, sampled every 5 cm.
PointCloud Room() {
  PointCloud c;
  auto plane = [&](const Eigen::Vector3d& o, const Eigen::Vector3d& u, const Eigen::Vector3d& v,
                   double lu, double lv) {
    for (double a = 0; a <= lu; a += 0.05)
      for (double b = 0; b <= lv; b += 0.05) c.xyz_m.push_back((o + a * u + b * v).cast<float>());
  };
  const Eigen::Vector3d X = Eigen::Vector3d::UnitX(), Y = Eigen::Vector3d::UnitY(),
                        Z = Eigen::Vector3d::UnitZ();
  plane({0, 0, 0}, X, Y, 8, 5);
  plane({0, 0, 0}, X, Z, 8, 3);
  plane({0, 5, 0}, X, Z, 8, 3);
  plane({0, 0, 0}, Y, Z, 5, 3);
  plane({2, 1, 0}, X, Z, 1, 1.5);  // a cabinet
  plane({5, 3, 0}, Y, Z, 1.2, 2);  // a partition
  return c;
}

TEST(MapAlignmentTest, AnotherSessionsMapAlignsToTheFirst) {
  const PointCloud target = Room();
  Eigen::Isometry3d T_target_source = Eigen::Isometry3d::Identity();
  T_target_source.linear() = Eigen::AngleAxisd(0.06, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  T_target_source.translation() = Eigen::Vector3d(0.35, -0.25, 0.05);
  PointCloud source;
  for (const Eigen::Vector3f& p : target.xyz_m)
    source.xyz_m.push_back((T_target_source.inverse() * p.cast<double>()).cast<float>());
  Result<reconstruction::MapAlignment> a =
      reconstruction::AlignMaps(source, target, Eigen::Isometry3d::Identity());
  ASSERT_TRUE(a.ok()) << a.status().ToString();
  EXPECT_LT((a->T_target_source.translation() - T_target_source.translation()).norm(), 0.02);
  EXPECT_LT(
      Eigen::AngleAxisd(a->T_target_source.linear() * T_target_source.linear().transpose()).angle(),
      0.005);
  EXPECT_GT(a->inlier_share, 0.8);

  PointCloud far;
  for (const Eigen::Vector3f& p : target.xyz_m) far.xyz_m.push_back(p + Eigen::Vector3f(30, 0, 0));
  Result<reconstruction::MapAlignment> none =
      reconstruction::AlignMaps(far, target, Eigen::Isometry3d::Identity());
  ASSERT_FALSE(none.ok());
  EXPECT_EQ(none.status().code(), StatusCode::kFailedPrecondition);
}

TEST(IhmFileTest, CsvRowsAreReadAndBadRowsNamed) {
  const std::string csv =
      "Part,No.,Name of equipment and machinery,Location,Materials,Parts where used,"
      "Approximate quantity,Unit,Status,Remarks\n"
      "I-2,I-2.01,Pipe insulation,\"Engine room, tank top, Fr. 5-9, port\",Asbestos,Lagging,"
      "approx. 12,m,pchm,\"says \"\"old\"\"\"\n"
      "\n"
      "I-2,I-2.02,Gaskets,,Asbestos,,,,,\n"
      "I-2,I-2.03,Cables,Corridor,Unobtainium,,,,,\n"
      "I-9,I-2.04,Cables,Corridor,PCBs,,a lot,,,\n"
      ",II.01,Sludge,\"Engine room, Fr. 6\",Oily sludge,,0.2 m3,,weird,\n"
      ",III.01,Batteries,\"Engine room\",Lead-acid batteries,,4,pcs,,\n";
  Result<ingest::IhmDocument> d = ingest::ParseIhmCsv(csv);
  ASSERT_TRUE(d.ok()) << d.status().ToString();
  EXPECT_EQ(d->rows, 6u);
  ASSERT_EQ(d->items.size(), 2u);
  const ihm::IhmItem& a = d->items[0];
  EXPECT_EQ(a.row, 2u);
  EXPECT_EQ(a.location, "Engine room, tank top, Fr. 5-9, port");
  EXPECT_EQ(a.material, "asbestos");
  EXPECT_EQ(a.status, "pchm");
  ASSERT_TRUE(a.quantity);
  EXPECT_DOUBLE_EQ(*a.quantity, 12.0);
  EXPECT_EQ(a.remarks, "says \"old\"");
  EXPECT_EQ(d->items[1].part, "III-1") << "part from the material's table";
  EXPECT_EQ(d->items[1].row, 8u);
  // Rows by line number, with the column.
  std::map<size_t, std::string> errors;
  for (const ingest::IhmRowError& e : d->errors)
    errors[e.row] += e.column + ": " + e.message + "; ";
  ASSERT_EQ(errors.size(), 4u);
  EXPECT_NE(errors[4].find("Location"), std::string::npos) << errors[4];
  EXPECT_NE(errors[5].find("'Unobtainium' is not a hazardous material"), std::string::npos);
  EXPECT_NE(errors[6].find("'I-9' is not an IHM part"), std::string::npos);
  EXPECT_NE(errors[6].find("'a lot' is not a quantity"), std::string::npos);
  EXPECT_NE(errors[7].find("'weird' is not a status"), std::string::npos) << errors[7];

  Result<ingest::IhmDocument> no_location = ingest::ParseIhmCsv("No.,Name,Materials\n1,x,PCB\n");
  ASSERT_FALSE(no_location.ok());
  EXPECT_NE(no_location.status().message().find("'Location'"), std::string::npos);
  EXPECT_FALSE(ingest::ParseIhmCsv("Name,Location,Materials\nx,\"open,PCB\n").ok());
  EXPECT_FALSE(ingest::ParseIhmCsv("").ok());
}

TEST(IhmFileTest, CsvMustBeUtf8) {
  // Excel's "CSV UTF-8" starts with a byte order mark; its names keep their letters.
  Result<ingest::IhmDocument> utf8 = ingest::ParseIhmCsv(
      "\xef\xbb\xbfNo.,Name,Location,Materials\n"
      "1,Dichtung,\"Maschinenraum, R\xc3\xbc"
      "ckseite\",Asbestos\n");
  ASSERT_TRUE(utf8.ok()) << utf8.status().ToString();
  ASSERT_EQ(utf8->items.size(), 1u);
  EXPECT_EQ(utf8->items[0].location,
            "Maschinenraum, R\xc3\xbc"
            "ckseite");
  // Windows-1252, a stray continuation byte, an overlong '/', a surrogate, a
  // sequence cut short: each refused with its line.
  for (const std::string bad : {"R\xfc"
                                "ck",
                                "\x80", "\xc0\xaf", "\xed\xa0\x80", "\xe2\x82"}) {
    Result<ingest::IhmDocument> d =
        ingest::ParseIhmCsv("No.,Name,Location,Materials\n1,x,Deck,PCB\n2,x," + bad + ",PCB\n");
    ASSERT_FALSE(d.ok()) << bad;
    EXPECT_EQ(d.status().code(), StatusCode::kInvalidArgument);
    EXPECT_NE(d.status().message().find("line 3: the IHM file is not UTF-8"), std::string::npos)
        << d.status().message();
  }
}

TEST(IhmFileTest, JsonItemsAndShipDefinitionsRoundTrip) {
  Result<ingest::IhmDocument> d = ingest::ParseIhmJson(
      R"({"items": [{"name": "Cable", "location": "Corridor, tank top", "material": "PCB",
          "quantity": 3, "unit": "m"}, {"name": "x", "material": "PCB"}]})");
  ASSERT_TRUE(d.ok()) << d.status().ToString();
  ASSERT_EQ(d->items.size(), 1u);
  EXPECT_DOUBLE_EQ(*d->items[0].quantity, 3.0);
  ASSERT_EQ(d->errors.size(), 1u);
  EXPECT_EQ(d->errors[0].row, 2u);
  EXPECT_FALSE(ingest::ParseIhmJson("{").ok());

  ihm::ShipDefinition s;
  s.name = "MV Test";
  s.frame = TwoDeckFrame();
  s.compartments = Compartments();
  ihm::ReferencePoint mark;
  mark.name = "ER corner";
  mark.ship_m = {3, 5, 1.2};
  s.reference_points = {mark};
  Result<ihm::ShipDefinition> back = ingest::ParseShipDefinition(ingest::ShipDefinitionJson(s));
  ASSERT_TRUE(back.ok()) << back.status().ToString();
  EXPECT_EQ(back->name, "MV Test");
  EXPECT_EQ(back->compartments.size(), 4u);
  EXPECT_EQ(back->compartments[3].xy_m[2], Eigen::Vector2d(16, 5));
  EXPECT_NEAR(back->frame.FrameX(25), 15.5, 1e-12);
  EXPECT_EQ(back->reference_points[0].ship_m, mark.ship_m);
  Result<ihm::ShipDefinition> bad = ingest::ParseShipDefinition(
      R"({"ship": "x", "frame_spacing": [{"from_frame": 0, "spacing_m": 0.6}],
          "decks": [{"name": "tank top", "z_m": 1.2}],
          "compartments": [{"name": "Hold", "deck": "poop", "outline_m": [[0,0],[1,0],[1,1]],
                            "z_m": [1, 2]}]})");
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.status().message().find("'Hold'"), std::string::npos) << bad.status().message();
}

}  // namespace
}  // namespace hazmap
