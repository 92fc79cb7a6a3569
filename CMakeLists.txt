cmake_minimum_required(VERSION 3.22)
project(vitreo VERSION 0.1.0 LANGUAGES C CXX)

# One build for the whole stack. Default build folder: build/ at the repository root, with
# every executable in build/bin/ named vitreo-<name> (scripts/build sets this up).

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(VITREO_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(VITREO_TSAN "Build with ThreadSanitizer (the planner's planning thread, the supervisor's mesh thread)" OFF)
option(VITREO_BUILD_TESTS "Build tests and benchmarks" ON)
# Off, every translation unit parses its own headers: a build that checks each file includes
# what it uses.
option(VITREO_PRECOMPILED_HEADERS "Precompile the headers the libraries and tests share" ON)

set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
set(CMAKE_LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/lib)
set(CMAKE_ARCHIVE_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/lib)

list(APPEND CMAKE_MODULE_PATH ${CMAKE_CURRENT_SOURCE_DIR}/cmake)
include(VitreoDependencies)
include(VitreoHelpers)

add_compile_options(-Wall -Wextra -Werror)
# LCM's generated coders move doubles through int64_t pointers (lcm_coretypes.h). Under strict
# aliasing GCC may keep a value-initialised message's zeros over the decoded values at -O3, so
# every translation unit that includes a generated header is built without that assumption.
add_compile_options(-fno-strict-aliasing)
if(VITREO_SANITIZE)
  # -O1 keeps sanitizer reports readable; GCC 12 raises false -Wmaybe-uninitialized warnings
  # inside the standard library when sanitizers are on, so that one warning stays a warning.
  # UBSan's vptr check is off: it trips inside LCM's own header (lcm-cpp-impl.hpp, the untyped
  # subscription's callback) on the first message delivered, with ASan reporting no memory
  # error there; every other undefined-behaviour check stays on and fatal. -g1 (line tables, no
  # variables) is all a report's stack needs, and compiles about a third faster than -g.
  add_compile_options(-fsanitize=address,undefined -fno-sanitize=vptr -fno-omit-frame-pointer
                      -fno-sanitize-recover=all -O1 -g1 -Wno-error=maybe-uninitialized)
  add_link_options(-fsanitize=address,undefined -fno-sanitize=vptr)
endif()
if(VITREO_TSAN)
  if(VITREO_SANITIZE)
    message(FATAL_ERROR "VITREO_TSAN and VITREO_SANITIZE cannot be combined")
  endif()
  add_compile_options(-fsanitize=thread -fno-omit-frame-pointer -O1 -g1
                      -Wno-error=maybe-uninitialized)
  add_link_options(-fsanitize=thread)
endif()

add_subdirectory(lcmtypes)
add_subdirectory(modules/core)
add_subdirectory(modules/robot_sim)
add_subdirectory(modules/mapper)
add_subdirectory(modules/planner)
add_subdirectory(modules/supervisor)
add_subdirectory(modules/world)

if(VITREO_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
