# The lockstep world: all four nodes in one process on in-memory LCM, with a virtual clock and
# fault injection on the bus. Used by the integration and end-to-end tests, the benchmarks and
# vitreo-world.
file(GLOB world_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
vitreo_add_library(world SOURCES ${world_sources}
  DEPS vitreo_robot_sim vitreo_mapper vitreo_planner vitreo_supervisor)
vitreo_add_executable(world SOURCES app/world_main.cpp DEPS vitreo_world)
