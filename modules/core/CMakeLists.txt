# Shared maths and plumbing: message I/O, configuration, loops, authentication, the B-spline
# surface and retina model, geometry. Sources are picked up by pattern so that each area can
# grow without touching this file.
file(GLOB_RECURSE core_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
vitreo_add_library(core
  SOURCES ${core_sources}
  DEPS vitreo_lcmtypes Eigen3::Eigen yaml-cpp OpenSSL::Crypto fcl vitreo_urdfdom Threads::Threads)
vitreo_add_executable(log-check SOURCES app/log_check_main.cpp DEPS vitreo_core)
vitreo_add_executable(keygen SOURCES app/keygen_main.cpp DEPS vitreo_core)
vitreo_add_executable(report SOURCES app/report_main.cpp DEPS vitreo_core)
vitreo_add_executable(record SOURCES app/record_main.cpp DEPS vitreo_core)
