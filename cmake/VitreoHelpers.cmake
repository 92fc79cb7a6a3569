# The standard and Eigen headers most sources include, precompiled once for the libraries and
# once for the tests: parsing them took 2-3 s of every translation unit's compile.
set(VITREO_SHARED_HEADERS <Eigen/Dense> <algorithm> <array> <cmath> <cstdint> <functional>
    <limits> <map> <memory> <optional> <sstream> <stdexcept> <string> <utility> <vector>)

# vitreo_precompile_headers(TARGET KIND [HEADER ...]): the shared headers and HEADERs,
# precompiled by the first target of each KIND (library, test) and reused by the others.
function(vitreo_precompile_headers target kind)
  if(NOT VITREO_PRECOMPILED_HEADERS)
    return()
  endif()
  get_property(first GLOBAL PROPERTY vitreo_precompiled_${kind})
  if(first)
    target_precompile_headers(${target} REUSE_FROM ${first})
  else()
    set_property(GLOBAL PROPERTY vitreo_precompiled_${kind} ${target})
    target_precompile_headers(${target} PRIVATE ${VITREO_SHARED_HEADERS} ${ARGN})
  endif()
endfunction()

# vitreo_add_library(NAME SOURCES ... DEPS ...): library vitreo_<NAME> with include/ public.
function(vitreo_add_library name)
  cmake_parse_arguments(ARG "" "" "SOURCES;DEPS" ${ARGN})
  add_library(vitreo_${name} STATIC ${ARG_SOURCES})
  target_include_directories(vitreo_${name} PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
  target_link_libraries(vitreo_${name} PUBLIC ${ARG_DEPS})
  vitreo_precompile_headers(vitreo_${name} library)
endfunction()

# vitreo_add_executable(NAME SOURCES ... DEPS ...): executable bin/vitreo-<NAME>.
function(vitreo_add_executable name)
  cmake_parse_arguments(ARG "" "" "SOURCES;DEPS" ${ARGN})
  add_executable(vitreo-${name} ${ARG_SOURCES})
  target_link_libraries(vitreo-${name} PRIVATE ${ARG_DEPS})
endfunction()
