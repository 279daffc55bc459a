# scdd: one build for the C core, the generated reference robots and the C tests.
#   cmake -S . -B build/cmake -DPython3_EXECUTABLE=.venv/bin/python && cmake --build build/cmake
#   ctest --test-dir build/cmake
cmake_minimum_required(VERSION 3.16)
project(scdd VERSION 0.1.0 LANGUAGES C)

# Release (-O3 -DNDEBUG) unless a build type is given: the core and the generated code are built
# with -Werror, and a build with no type has no -O at all
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "the build type (default Release)" FORCE)
  message(STATUS "scdd: no CMAKE_BUILD_TYPE given, building Release")
endif()

option(SCDD_USE_FLOAT "scdd_real is float (single-precision FPU) instead of double" OFF)
option(SCDD_BUILD_TESTS "build the C tests" ON)
set(SCDD_ROBOTS five_bar triglide hexa CACHE STRING "reference robots generated into the build tree")

# the layout: lib/ (the C core), include/scdd/ (its header), firmware_sim/ (the real-time loop's
# plant and controller; target/ the emulated Cortex-M4F), pytests/c/ (the core's C test), and the
# generator, a Python package with the reference robots and its templates, in tools/scdd/
set(SCDD_SRC ${CMAKE_CURRENT_SOURCE_DIR})
set(SCDD_PKG ${CMAKE_CURRENT_SOURCE_DIR}/tools/scdd)

set(CMAKE_C_STANDARD 99)
set(CMAKE_C_STANDARD_REQUIRED ON)
set(CMAKE_C_EXTENSIONS OFF)
# the core and the generated code; the C tests get the basic set
set(SCDD_TEST_WARNINGS -Wall -Wextra -Werror -pedantic -Wvla -Wshadow)
set(SCDD_WARNINGS ${SCDD_TEST_WARNINGS} -Wconversion -Wdouble-promotion -Wundef -Wmissing-prototypes)

find_package(Python3 COMPONENTS Interpreter REQUIRED)
include(GNUInstallDirs)

# the hand-written core, a static library in the configured precision (scdd::scdd) and, for
# installing, in the other one too: scdd_double and scdd_float carry their SCDD_USE_FLOAT
set(SCDD_CORE_SOURCES ${SCDD_SRC}/lib/scdd_core.c ${SCDD_SRC}/lib/scdd_linalg.c)
foreach(prec double float)
  add_library(scdd_${prec} STATIC ${SCDD_CORE_SOURCES})
  target_include_directories(scdd_${prec} PUBLIC $<BUILD_INTERFACE:${SCDD_SRC}/include>
                             $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
  target_compile_options(scdd_${prec} PRIVATE ${SCDD_WARNINGS} -fstack-usage)
  if(NOT MSVC)
    target_link_libraries(scdd_${prec} PUBLIC m)  # by name: find_library(m) misses a toolchain's own (newlib)
  endif()
  set_target_properties(scdd_${prec} PROPERTIES EXPORT_NAME ${prec})
endforeach()
target_compile_definitions(scdd_float PUBLIC SCDD_USE_FLOAT)
if(SCDD_USE_FLOAT)
  set(SCDD_CORE scdd_float)
else()
  set(SCDD_CORE scdd_double)
endif()
add_library(scdd ALIAS ${SCDD_CORE})
add_library(scdd::scdd ALIAS ${SCDD_CORE})

# generated robots: build/gen/<robot>/, nothing generated in the source tree
# (recursive, and globbed again by every build: a module added, moved into a subpackage or removed)
file(GLOB_RECURSE SCDD_GENERATOR_SOURCES LIST_DIRECTORIES false CONFIGURE_DEPENDS
     ${SCDD_PKG}/*.py ${SCDD_PKG}/*.j2 ${SCDD_PKG}/*.c ${SCDD_PKG}/*.h)
foreach(robot IN LISTS SCDD_ROBOTS)
  set(gen ${CMAKE_CURRENT_BINARY_DIR}/gen/${robot})
  set(srcs ${gen}/${robot}.c ${gen}/${robot}_kernels.c)
  add_custom_command(
    OUTPUT ${srcs} ${gen}/${robot}.h
    COMMAND ${CMAKE_COMMAND} -E env PYTHONPATH=${CMAKE_CURRENT_SOURCE_DIR}/tools
            ${Python3_EXECUTABLE} -m scdd gen ${SCDD_PKG}/model/robots/${robot}.toml -o ${gen} --force
    DEPENDS ${SCDD_PKG}/model/robots/${robot}.toml ${SCDD_GENERATOR_SOURCES}
    COMMENT "scdd gen ${robot}")
  add_library(scdd_${robot} STATIC ${srcs})
  add_library(scdd::${robot} ALIAS scdd_${robot})
  target_include_directories(scdd_${robot} PUBLIC ${gen})
  target_compile_options(scdd_${robot} PRIVATE ${SCDD_WARNINGS} -fstack-usage)
  target_link_libraries(scdd_${robot} PUBLIC scdd)
endforeach()

if(SCDD_BUILD_TESTS)
  enable_testing()
  add_executable(test_linalg ${SCDD_SRC}/pytests/c/test_linalg.c)
  target_link_libraries(test_linalg PRIVATE scdd)
  target_compile_options(test_linalg PRIVATE ${SCDD_TEST_WARNINGS})
  add_test(NAME linalg COMMAND test_linalg)
  foreach(robot IN LISTS SCDD_ROBOTS)
    string(TOUPPER ${robot} upper)
    add_executable(test_consistency_${robot} ${SCDD_PKG}/generator/templates/consistency.c)
    target_link_libraries(test_consistency_${robot} PRIVATE scdd_${robot})
    target_compile_options(test_consistency_${robot} PRIVATE ${SCDD_TEST_WARNINGS})
    target_compile_definitions(test_consistency_${robot} PRIVATE ROBOT_HEADER="${robot}.h"
                               ROBOT_PREFIX=${robot} ROBOT_UPPER=${upper})
    add_test(NAME consistency_${robot} COMMAND test_consistency_${robot})
  endforeach()
endif()

# the simulated real-time loop (firmware_sim/): plant and controller per robot, over LCM.
# LCM comes from the pinned PyPI package: -DCMAKE_PREFIX_PATH=<venv site-packages>
option(SCDD_WITH_LCM "build the LCM plant and controller of firmware_sim/" OFF)
if(SCDD_WITH_LCM)
  find_package(lcm REQUIRED)
  foreach(robot IN LISTS SCDD_ROBOTS)
    string(TOUPPER ${robot} upper)
    set(gen ${CMAKE_CURRENT_BINARY_DIR}/gen/${robot})
    set(rgen ${CMAKE_CURRENT_BINARY_DIR}/gen/${robot}_rigid)
    set(hil ${CMAKE_CURRENT_BINARY_DIR}/hil/${robot})
    set(rsrcs ${rgen}/${robot}_rigid.c ${rgen}/${robot}_rigid_kernels.c)
    add_custom_command(
      OUTPUT ${rsrcs} ${rgen}/${robot}_rigid.h
      COMMAND ${CMAKE_COMMAND} -E env PYTHONPATH=${CMAKE_CURRENT_SOURCE_DIR}/tools
              ${Python3_EXECUTABLE} -m scdd gen ${SCDD_PKG}/model/robots/${robot}.toml --rigid -o ${rgen} --force
      DEPENDS ${SCDD_PKG}/model/robots/${robot}.toml ${SCDD_GENERATOR_SOURCES}
      COMMENT "scdd gen --rigid ${robot}")
    add_library(scdd_${robot}_rigid STATIC ${rsrcs})
    target_include_directories(scdd_${robot}_rigid PUBLIC ${rgen})
    target_compile_options(scdd_${robot}_rigid PRIVATE ${SCDD_WARNINGS})
    target_link_libraries(scdd_${robot}_rigid PUBLIC scdd)
    set(msgs ${hil}/scdd_msgs_${robot}_state.c ${hil}/scdd_msgs_${robot}_command.c)
    add_custom_command(
      OUTPUT ${msgs} ${hil}/${robot}_hil.h
      COMMAND ${CMAKE_COMMAND} -E env PYTHONPATH=${CMAKE_CURRENT_SOURCE_DIR}/tools
              ${Python3_EXECUTABLE} -m scdd hilgen ${SCDD_PKG}/model/robots/${robot}.toml -o ${hil} --force
      COMMAND lcm-gen -c --c-cpath ${hil} --c-hpath ${hil} ${hil}/${robot}.lcm
      DEPENDS ${SCDD_PKG}/model/robots/${robot}.toml ${SCDD_GENERATOR_SOURCES}
      COMMENT "lcm types of ${robot}")
    foreach(prog plant controller)
      add_executable(${prog}_${robot} ${SCDD_SRC}/firmware_sim/${prog}.c ${msgs})
      target_include_directories(${prog}_${robot} PRIVATE ${hil})
      target_compile_definitions(${prog}_${robot} PRIVATE HIL_HEADER="${robot}_hil.h")
      target_compile_options(${prog}_${robot} PRIVATE -Wall -Wextra -Werror)
    endforeach()
    target_compile_definitions(plant_${robot} PRIVATE ROBOT_HEADER="${robot}.h" ROBOT_PREFIX=${robot}
                               ROBOT_UPPER=${upper})
    target_link_libraries(plant_${robot} PRIVATE scdd_${robot} lcm m)
    target_compile_definitions(controller_${robot} PRIVATE ROBOT_HEADER="${robot}_rigid.h"
                               ROBOT_PREFIX=${robot}_rigid ROBOT_UPPER=${upper}_RIGID)
    target_link_libraries(controller_${robot} PRIVATE scdd_${robot}_rigid lcm m)
  endforeach()
endif()

# install: the core as sources and its header, the generator, and a CMake package that builds the
# core with the consumer's compiler and flags (as CMSIS does), so one install serves the host and
# any cross toolchain:
#   cmake --install build --prefix P;  then in a project: find_package(scdd) with
#   CMAKE_PREFIX_PATH=P and scdd_add_robot(<target> <description.toml> [FLOAT] [PREFIX name])
install(FILES ${SCDD_SRC}/include/scdd/scdd.h DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/scdd)
install(FILES ${SCDD_CORE_SOURCES} DESTINATION ${CMAKE_INSTALL_DATADIR}/scdd/src)
# the generator (robots, templates inside), and the C it reads in scdd/_csrc/, as in a wheel
install(DIRECTORY tools/scdd DESTINATION ${CMAKE_INSTALL_DATADIR}/scdd/tools
        PATTERN "__pycache__" EXCLUDE PATTERN "*.pyc" EXCLUDE)
foreach(dir include lib firmware_sim pytests/c)
  get_filename_component(parent ${dir} DIRECTORY)
  install(DIRECTORY ${dir} DESTINATION ${CMAKE_INSTALL_DATADIR}/scdd/tools/scdd/_csrc/${parent})
endforeach()
install(FILES LICENSE DESTINATION ${CMAKE_INSTALL_DATADIR}/scdd)
# the emulated Cortex-M4F board (QEMU mps2-an386): startup, linker script, semihosting console
install(FILES firmware_sim/target/startup.c firmware_sim/target/semihost.c firmware_sim/target/scdd_target.h
        firmware_sim/target/mps2_an386.ld DESTINATION ${CMAKE_INSTALL_DATADIR}/scdd/board/mps2_an386)
include(CMakePackageConfigHelpers)
# no binaries in the package: it fits a consumer of any pointer size (an ARM toolchain's 32 bits)
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/scddConfigVersion.cmake
                                 VERSION ${PROJECT_VERSION} COMPATIBILITY SameMajorVersion ARCH_INDEPENDENT)
# the interpreter that built this install: scdd_add_robot's default while it can still run the generator
get_filename_component(SCDD_INSTALL_PYTHON "${Python3_EXECUTABLE}" ABSOLUTE)  # not REALPATH: a venv's link
file(CONFIGURE OUTPUT ${CMAKE_CURRENT_BINARY_DIR}/scddPython.cmake
     CONTENT "set(SCDD_INSTALL_PYTHON \"@SCDD_INSTALL_PYTHON@\")\n" @ONLY)
install(FILES cmake/scddConfig.cmake ${CMAKE_CURRENT_BINARY_DIR}/scddConfigVersion.cmake
        ${CMAKE_CURRENT_BINARY_DIR}/scddPython.cmake DESTINATION ${CMAKE_INSTALL_DATADIR}/cmake/scdd)
