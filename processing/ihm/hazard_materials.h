// The hazardous materials an IHM lists (Table A and B of IMO's IHM guidelines,
// and the wastes and stores of parts II and III), with where each is usually
// found: the surface classes that make a place suspect, and the gases that
// betray it. These are the linking rules between IHM items and observations.
#pragma once

#include <string>
#include <string_view>
#include <vector>

namespace hazmap::ihm {

struct HazardMaterial {
  std::string key;                           // stable id: "asbestos", "pcb", ...
  std::string name;                          // for people
  std::string table;                         // "A" or "B" (part I), "II" wastes, "III" stores
  std::vector<std::string> aliases;          // lower case, as IHMs write them
  std::vector<std::string> suspect_classes;  // surface class names (the session's classes.json)
  std::vector<std::string> gas_species;      // gas.csv species names
};

const std::vector<HazardMaterial>& HazardMaterials();
// By key, name or alias, case and punctuation ignored; the text may add
// detail after it ("Asbestos (chrysotile)", "PCBs in capacitors"). nullptr when none.
const HazardMaterial* FindMaterial(std::string_view text);
const HazardMaterial* MaterialByKey(std::string_view key);
// Classes whose sighting alone calls for an IHM entry (or a sample that clears
// it): insulation, gaskets and flanges, coatings, cable trays, electrical
// panels. A cut should not meet them unless the IHM says they are clean.
const std::vector<std::string>& HazardSightingClasses();
// True when some material lists `class_name` as a suspect class.
bool IsSuspectClass(std::string_view class_name);

}  // namespace hazmap::ihm
