# SQLite catalog, OpenVDB grid files, durable file writes. No RPC.
add_library(hazmap_storage STATIC sqlite.cpp catalog.cpp catalog_ihm.cpp files.cpp states.cpp)
add_library(hazmap::storage ALIAS hazmap_storage)
target_link_libraries(hazmap_storage PUBLIC hazmap::processing PRIVATE SQLite::SQLite3)
hazmap_target_warnings(hazmap_storage)

# OpenVDB is heavy to compile: its headers live in these three translation units.
add_library(hazmap_storage_vdb STATIC point_grid.cpp gas_grid.cpp label_grid.cpp)
add_library(hazmap::storage_vdb ALIAS hazmap_storage_vdb)
target_link_libraries(hazmap_storage_vdb PUBLIC hazmap::storage PRIVATE OpenVDB::openvdb TBB::tbb)
hazmap_target_warnings(hazmap_storage_vdb)
