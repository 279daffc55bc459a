# scdd: one build for the C core, the generated reference robots and the C tests.
#   cmake -S . -B build/cmake -DPython3_EXECUTABLE=.venv/bin/python && cmake --build build/cmake
#   ctest --test-dir build/cmake
cmake_minimum_required(VERSION 3.16)
project(scdd VERSION 0.1.0 LANGUAGES C)

option(SCDD_USE_FLOAT "scdd_real is float (single-precision FPU) instead of double" OFF)
option(SCDD_BUILD_TESTS "build the C tests" ON)
set(SCDD_ROBOTS five_bar triglide hexa CACHE STRING "reference robots generated into the build tree")

set(CMAKE_C_STANDARD 99)
set(CMAKE_C_STANDARD_REQUIRED ON)
set(CMAKE_C_EXTENSIONS OFF)
set(SCDD_WARNINGS -Wall -Wextra -Werror -pedantic -Wvla -Wshadow)

find_package(Python3 COMPONENTS Interpreter REQUIRED)

# the hand-written core: an OBJECT library, then a static library
add_library(scdd_core OBJECT lib/scdd_core.c lib/scdd_linalg.c)
target_include_directories(scdd_core PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>)
target_compile_options(scdd_core PRIVATE ${SCDD_WARNINGS} -fstack-usage)
if(SCDD_USE_FLOAT)
  target_compile_definitions(scdd_core PUBLIC SCDD_USE_FLOAT)
endif()
add_library(scdd STATIC $<TARGET_OBJECTS:scdd_core>)
add_library(scdd::scdd ALIAS scdd)
target_link_libraries(scdd PUBLIC scdd_core m)

# generated robots: build/gen/<robot>/, nothing generated in the source tree
file(GLOB SCDD_GENERATOR_SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/tools/scdd/*.py
     ${CMAKE_CURRENT_SOURCE_DIR}/tools/scdd/c_templates/*.in)
foreach(robot IN LISTS SCDD_ROBOTS)
  set(gen ${CMAKE_CURRENT_BINARY_DIR}/gen/${robot})
  set(srcs)
  foreach(part chains common scdd dense inverse sim)
    list(APPEND srcs ${gen}/${robot}_${part}.c)
  endforeach()
  add_custom_command(
    OUTPUT ${srcs} ${gen}/${robot}.h
    COMMAND ${CMAKE_COMMAND} -E env PYTHONPATH=${CMAKE_CURRENT_SOURCE_DIR}/tools
            ${Python3_EXECUTABLE} -m scdd gen ${CMAKE_CURRENT_SOURCE_DIR}/robots/${robot}.toml -o ${gen}
    DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/robots/${robot}.toml ${SCDD_GENERATOR_SOURCES}
    COMMENT "scdd gen ${robot}")
  add_library(scdd_${robot} STATIC ${srcs})
  add_library(scdd::${robot} ALIAS scdd_${robot})
  target_include_directories(scdd_${robot} PUBLIC ${gen})
  target_compile_options(scdd_${robot} PRIVATE ${SCDD_WARNINGS} -fstack-usage)
  target_link_libraries(scdd_${robot} PUBLIC scdd)
endforeach()

if(SCDD_BUILD_TESTS)
  enable_testing()
  add_executable(test_linalg pytests/c/test_linalg.c)
  target_link_libraries(test_linalg PRIVATE scdd)
  target_compile_options(test_linalg PRIVATE ${SCDD_WARNINGS})
  add_test(NAME linalg COMMAND test_linalg)
  foreach(robot IN LISTS SCDD_ROBOTS)
    string(TOUPPER ${robot} upper)
    add_executable(test_consistency_${robot} pytests/c/test_consistency.c)
    target_link_libraries(test_consistency_${robot} PRIVATE scdd_${robot})
    target_compile_options(test_consistency_${robot} PRIVATE ${SCDD_WARNINGS})
    target_compile_definitions(test_consistency_${robot} PRIVATE ROBOT_HEADER="${robot}.h"
                               ROBOT_PREFIX=${robot} ROBOT_UPPER=${upper})
    add_test(NAME consistency_${robot} COMMAND test_consistency_${robot})
  endforeach()
endif()
