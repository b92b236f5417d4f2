#include "processing/ihm/hazard_materials.h"

#include "processing/core/text_words.h"

namespace hazmap::ihm {

const std::vector<HazardMaterial>& HazardMaterials() {
  static const std::vector<HazardMaterial> kMaterials = {
      {"asbestos",
       "Asbestos",
       "A",
       {"asbestos", "asb", "acm", "chrysotile", "amosite", "crocidolite",
        "asbestos containing material"},
       {"insulation", "gasket_flange"},
       {}},
      {"pcb",
       "Polychlorinated biphenyls (PCBs)",
       "A",
       {"pcb", "pcbs", "polychlorinated biphenyl", "polychlorinated biphenyls"},
       {"cable_tray", "electrical_panel", "coating_area"},
       {}},
      {"ods",
       "Ozone-depleting substances",
       "A",
       {"ods", "ozone depleting substances", "ozone depleting substance", "cfc", "cfcs", "hcfc",
        "halon", "r 22", "r22", "r 12", "r12", "r 11", "refrigerant"},
       {"machinery", "insulation"},
       {}},
      {"organotin",
       "Anti-fouling with organotin compounds (TBT)",
       "A",
       {"tbt", "organotin", "organotin compounds", "tributyltin", "anti fouling", "antifouling"},
       {"coating_area", "hull_plating"},
       {}},
      {"cybutryne",
       "Anti-fouling with cybutryne",
       "A",
       {"cybutryne"},
       {"coating_area", "hull_plating"},
       {}},
      {"cadmium",
       "Cadmium and its compounds",
       "B",
       {"cadmium", "cd"},
       {"coating_area", "electrical_panel"},
       {}},
      {"chromium_vi",
       "Hexavalent chromium and its compounds",
       "B",
       {"hexavalent chromium", "chromium vi", "cr vi", "cr6", "chromate"},
       {"coating_area"},
       {}},
      {"lead",
       "Lead and its compounds",
       "B",
       {"lead", "pb", "lead compounds", "red lead"},
       {"coating_area", "cable_tray", "electrical_panel"},
       {}},
      {"mercury",
       "Mercury and its compounds",
       "B",
       {"mercury", "hg"},
       {"light_fixture", "electrical_panel"},
       {}},
      {"pbb_pbde",
       "Polybrominated biphenyls and diphenyl ethers",
       "B",
       {"pbb", "pbde", "pbbs", "pbdes", "polybrominated biphenyls",
        "polybrominated diphenyl ethers"},
       {"cable_tray", "electrical_panel"},
       {}},
      {"pcn",
       "Polychlorinated naphthalenes",
       "B",
       {"pcn", "pcns", "polychlorinated naphthalenes"},
       {"cable_tray", "coating_area"},
       {}},
      {"radioactive",
       "Radioactive substances",
       "B",
       {"radioactive", "radioactive substances"},
       {"light_fixture"},
       {}},
      {"sccp",
       "Short-chain chlorinated paraffins",
       "B",
       {"sccp", "sccps", "short chain chlorinated paraffins"},
       {"cable_tray", "coating_area"},
       {}},
      {"oily_waste",
       "Oily waste and sludge",
       "II",
       {"oily sludge", "sludge", "oily waste", "waste oil", "bilge water", "oily bilge water"},
       {"tank"},
       {"CH4"}},
      {"sewage", "Sewage", "II", {"sewage", "black water", "grey water"}, {"tank"}, {"CH4"}},
      {"batteries",
       "Batteries (lead-acid)",
       "III",
       {"lead acid batteries", "lead acid battery", "batteries", "battery"},
       {"electrical_panel"},
       {"H2"}},
      {"fuel_oil",
       "Fuel oil",
       "III",
       {"fuel oil", "diesel oil", "marine gas oil", "mgo", "hfo", "mdo"},
       {"tank", "machinery"},
       {}},
      {"lubricating_oil",
       "Lubricating and hydraulic oil",
       "III",
       {"lubricating oil", "lube oil", "hydraulic oil"},
       {"tank", "machinery"},
       {}},
  };
  return kMaterials;
}

const HazardMaterial* MaterialByKey(std::string_view key) {
  for (const HazardMaterial& m : HazardMaterials())
    if (m.key == key) return &m;
  return nullptr;
}

const HazardMaterial* FindMaterial(std::string_view text) {
  const std::string t = Words(text);
  if (t == " ") return nullptr;
  // The longest name found as whole words at the start, then anywhere.
  const HazardMaterial* best = nullptr;
  size_t best_len = 0, best_pos = std::string::npos;
  for (const HazardMaterial& m : HazardMaterials()) {
    std::vector<std::string> names = m.aliases;
    names.push_back(m.key);
    names.push_back(m.name);
    for (const std::string& n : names) {
      const std::string w = Words(n);
      const size_t pos = t.find(w);
      if (pos == std::string::npos) continue;
      if (pos < best_pos || (pos == best_pos && w.size() > best_len)) {
        best = &m;
        best_len = w.size();
        best_pos = pos;
      }
    }
  }
  return best;
}

const std::vector<std::string>& HazardSightingClasses() {
  static const std::vector<std::string> kClasses = {"insulation", "gasket_flange", "coating_area",
                                                    "cable_tray", "electrical_panel"};
  return kClasses;
}

bool IsSuspectClass(std::string_view class_name) {
  for (const HazardMaterial& m : HazardMaterials())
    for (const std::string& c : m.suspect_classes)
      if (c == class_name) return true;
  return false;
}

}  // namespace hazmap::ihm
