# One folder and one executable per process (colon3r_add_service): colon3r-ingest, -teacher,
# -reliability, -student, -gate (SERVICES.md §3). Each is wiring around colon3r::adaptation.
if(NOT TARGET colon3r::transport OR NOT TARGET colon3r::adaptation)
  return()
endif()
add_subdirectory(common)
foreach(_service ingest teacher reliability student gate)
  colon3r_add_service(${_service}
    SOURCES ${_service}/main.cpp ${_service}/${_service}_service.cpp
    DEPS colon3r::service_runtime nlohmann_json::nlohmann_json)
endforeach()
# The ingest also runs the live path: capture -> windows on colon3r/LiveWindow (ingest/live_ingest.hpp).
target_sources(colon3r-ingest PRIVATE ingest/live_ingest.cpp)
# The gate also serves the operators' dashboard over HTTP (gate/dashboard.hpp).
target_sources(colon3r-gate PRIVATE gate/dashboard.cpp gate/dashboard_server.cpp)
target_link_libraries(colon3r-gate PRIVATE httplib::httplib)
# colon3r-mapper: the global map of the live stream (needs colon3r::mapping).
if(TARGET colon3r::mapping)
  colon3r_add_service(mapper
    SOURCES mapper/main.cpp mapper/mapper_service.cpp
    DEPS colon3r::service_runtime colon3r::mapping nlohmann_json::nlohmann_json)
endif()
