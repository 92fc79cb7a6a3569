# Tests: one executable per directory, each gtest case a ctest test with a label.
include(GoogleTest)

# vitreo_add_test_dir(DIR LABEL DEPS...): every DIR/*_test.cpp into one executable.
function(vitreo_add_test_dir dir label)
  file(GLOB test_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${dir}/*_test.cpp)
  if(NOT test_sources)
    return()
  endif()
  string(REPLACE "/" "_" target ${dir})
  add_executable(vitreo_${target}_tests ${test_sources})
  target_link_libraries(vitreo_${target}_tests PRIVATE ${ARGN} GTest::gtest_main GTest::gmock)
  target_compile_definitions(vitreo_${target}_tests PRIVATE
    VITREO_SOURCE_DIR="${PROJECT_SOURCE_DIR}" VITREO_BINARY_DIR="${PROJECT_BINARY_DIR}")
  set_target_properties(vitreo_${target}_tests PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/tests)
  vitreo_precompile_headers(vitreo_${target}_tests test <gtest/gtest.h> <random>)
  # ctest starts the costliest tests first (until it has measured them): a long end-to-end test
  # started last would run alone on one core at the end.
  set(cost 1)
  if(label STREQUAL "integration")
    set(cost 10)
  elseif(label STREQUAL "e2e")
    set(cost 100)
  endif()
  gtest_discover_tests(vitreo_${target}_tests
    PROPERTIES LABELS ${label} TIMEOUT 1200 COST ${cost}
    WORKING_DIRECTORY ${PROJECT_SOURCE_DIR}
    DISCOVERY_TIMEOUT 60)
endfunction()

# Test support compiled once: the planner's analytic eyes, fitted models and coverage oracle.
add_library(vitreo_planner_test_support STATIC planner/planner_test_support.cpp)
target_link_libraries(vitreo_planner_test_support PUBLIC vitreo_planner GTest::gtest)

vitreo_add_test_dir(core unit vitreo_core)
vitreo_add_test_dir(robot_sim unit vitreo_robot_sim)
vitreo_add_test_dir(mapper unit vitreo_mapper)
vitreo_add_test_dir(planner unit vitreo_planner_test_support)
add_dependencies(vitreo_planner_tests vitreo-tsp)  # TspCommand.* run the executable
vitreo_add_test_dir(supervisor unit vitreo_supervisor vitreo_world)
# The heap counter replaces malloc in the executables whose tests check that fixed-rate code
# does not allocate; on the in-memory bus, what its lcm_publish allocates is left out
# (tests/support/heap_counter.hpp).
foreach(target vitreo_robot_sim_tests vitreo_mapper_tests vitreo_supervisor_tests)
  target_sources(${target} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/support/heap_counter.cpp
    ${CMAKE_CURRENT_SOURCE_DIR}/support/memq_publish_uncounted.cpp)
endforeach()

vitreo_add_test_dir(integration integration vitreo_robot_sim vitreo_mapper vitreo_planner_test_support vitreo_supervisor vitreo_world)

# Under ThreadSanitizer scripts/test runs only the tests of the nodes' own threads (the
# planner's planning thread, the supervisor's mesh thread): an executable of their files spares
# building the other integration tests with the sanitizer.
if(VITREO_TSAN)
  add_executable(vitreo_thread_tests integration/planner_world_test.cpp
    integration/supervisor_faults_test.cpp)
  target_link_libraries(vitreo_thread_tests PRIVATE vitreo_robot_sim vitreo_mapper
    vitreo_planner_test_support vitreo_supervisor vitreo_world GTest::gtest_main)
  target_compile_definitions(vitreo_thread_tests PRIVATE
    VITREO_SOURCE_DIR="${PROJECT_SOURCE_DIR}" VITREO_BINARY_DIR="${PROJECT_BINARY_DIR}")
  set_target_properties(vitreo_thread_tests PROPERTIES
    RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/tests)
endif()
vitreo_add_test_dir(e2e e2e vitreo_robot_sim vitreo_mapper vitreo_planner vitreo_supervisor vitreo_world)

# Benchmarks: every tests/bench/<name>_bench.cpp is bin/vitreo-bench-<name>, a Google Benchmark
# or self-reporting executable (see docs/benchmarks.md). They are built, never run by ctest.
file(GLOB bench_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/bench/*_bench.cpp)
foreach(bench_source ${bench_sources})
  get_filename_component(bench_name ${bench_source} NAME_WE)
  string(REGEX REPLACE "_bench$" "" bench_name ${bench_name})
  string(REPLACE "_" "-" bench_name ${bench_name})
  add_executable(vitreo-bench-${bench_name} ${bench_source})
  target_link_libraries(vitreo-bench-${bench_name} PRIVATE
    vitreo_robot_sim vitreo_mapper vitreo_planner_test_support vitreo_supervisor vitreo_world
    benchmark::benchmark)
  target_compile_definitions(vitreo-bench-${bench_name} PRIVATE VITREO_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
endforeach()
target_sources(vitreo-bench-safety PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/support/heap_counter.cpp)

# Four processes over real UDP multicast in a private network namespace (needs root).
add_test(NAME integration.udp_launch
  COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/integration/udp_launch_test.sh ${PROJECT_SOURCE_DIR} ${PROJECT_BINARY_DIR})
set_tests_properties(integration.udp_launch PROPERTIES LABELS integration TIMEOUT 120 RUN_SERIAL TRUE)

# The log recorder, the planner's state queue and the simulator's loop without allocation over
# real UDP multicast, in a private network namespace (needs root).
add_executable(vitreo_udp_tests ${CMAKE_CURRENT_SOURCE_DIR}/udp/log_recorder_test.cpp
  ${CMAKE_CURRENT_SOURCE_DIR}/udp/planner_state_queue_test.cpp
  ${CMAKE_CURRENT_SOURCE_DIR}/udp/udp_realtime_test.cpp
  ${CMAKE_CURRENT_SOURCE_DIR}/support/heap_counter.cpp)
target_link_libraries(vitreo_udp_tests PRIVATE vitreo_core vitreo_robot_sim vitreo_planner
  GTest::gtest_main)
target_compile_definitions(vitreo_udp_tests PRIVATE VITREO_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
set_target_properties(vitreo_udp_tests PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/tests)
add_test(NAME integration.udp_queues
  COMMAND ${PROJECT_SOURCE_DIR}/scripts/netns-run $<TARGET_FILE:vitreo_udp_tests>)
set_tests_properties(integration.udp_queues PROPERTIES LABELS integration TIMEOUT 60 RUN_SERIAL TRUE)

# Every C++ source follows .clang-format.
add_test(NAME format COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/format_check.sh ${PROJECT_SOURCE_DIR})
set_tests_properties(format PROPERTIES LABELS unit)
