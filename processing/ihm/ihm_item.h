// One item of a ship's Inventory of Hazardous Materials, as the IHM lists it.
#pragma once

#include <cstdint>
#include <optional>
#include <string>

namespace hazmap::ihm {

struct IhmItem {
  int64_t id = 0, document_id = 0;  // catalog ids (0 before import)
  size_t row = 0;             // CSV: line number in the file; JSON: position in "items", from 1
  std::string part;           // I-1 paints and coatings, I-2 equipment and machinery, I-3 structure
                              // and hull, II operational wastes, III-1..3 stores, liquids, goods
  std::string number;         // the IHM's own item number
  std::string name;           // equipment, paint application, structural element, waste or store
  std::string location;       // as written
  std::string material_text;  // as written
  std::string material;       // HazardMaterial key
  std::string parts_where_used;
  std::optional<double> quantity;
  std::string unit;
  std::string status = "contained";  // contained | pchm (potentially containing) | removed
  std::string source_document, source_page, remarks;
};

}  // namespace hazmap::ihm
