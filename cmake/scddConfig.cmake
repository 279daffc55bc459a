# scdd's CMake package: the core, built from its sources with the consumer's compiler and flags (a
# host build and a cross build with a toolchain file alike: the package holds no binaries), and
# scdd_add_robot.
#   find_package(scdd REQUIRED)            (CMAKE_PREFIX_PATH = the install prefix)
#   scdd_add_robot(my_robot robots/my_robot.toml [FLOAT] [PREFIX name] [METHODS scdd lda ...] [N_EK n])
#   target_link_libraries(firmware PRIVATE my_robot)
# Targets: scdd::double, scdd::float (the core in each precision, static libraries of this project,
# built only when something links them), scdd::scdd (= scdd::float when SCDD_USE_FLOAT is on where
# the package is first found, else scdd::double).
get_filename_component(_scdd_prefix "${CMAKE_CURRENT_LIST_DIR}/../../.." ABSOLUTE)
set(SCDD_DATA_DIR "${_scdd_prefix}/share/scdd")
set(SCDD_INCLUDE_DIR "${_scdd_prefix}/include")
set(SCDD_ROBOTS_DIR "${SCDD_DATA_DIR}/tools/scdd/model/robots")  # the reference robots' descriptions
set(SCDD_BOARD_DIR "${SCDD_DATA_DIR}/board/mps2_an386")     # QEMU's Cortex-M4F board: startup, linker script, console
include("${CMAKE_CURRENT_LIST_DIR}/scddPython.cmake" OPTIONAL)  # SCDD_INSTALL_PYTHON
set(SCDD_PYTHON_EXECUTABLE "" CACHE FILEPATH
    "a Python 3.11+ with numpy that runs the scdd generator (default: the one that built the install, else the one find_package(Python3) finds)")

get_property(_scdd_languages GLOBAL PROPERTY ENABLED_LANGUAGES)
if(NOT "C" IN_LIST _scdd_languages)
  message(FATAL_ERROR "find_package(scdd): the scdd core is C: enable the language C before it "
                      "(project(<name> C) or enable_language(C))")
endif()

if(NOT TARGET scdd::double)  # once per build, however many directories call find_package(scdd)
  foreach(_scdd_prec double float)
    add_library(scdd_core_${_scdd_prec} STATIC EXCLUDE_FROM_ALL
                "${SCDD_DATA_DIR}/src/scdd_core.c" "${SCDD_DATA_DIR}/src/scdd_linalg.c")
    target_include_directories(scdd_core_${_scdd_prec} PUBLIC "${SCDD_INCLUDE_DIR}")
    set_target_properties(scdd_core_${_scdd_prec} PROPERTIES C_STANDARD 99 C_STANDARD_REQUIRED ON C_EXTENSIONS OFF)
    # sqrt need not set errno (nothing reads it): one instruction, results unchanged
    target_compile_options(scdd_core_${_scdd_prec} PRIVATE
                           $<$<C_COMPILER_ID:GNU,Clang,AppleClang>:-fno-math-errno>)
    if(NOT MSVC)
      # libm by name: find_library(m) does not see a cross toolchain's own (newlib's libm.a)
      target_link_libraries(scdd_core_${_scdd_prec} PUBLIC m)
    endif()
    add_library(scdd::${_scdd_prec} ALIAS scdd_core_${_scdd_prec})
  endforeach()
  target_compile_definitions(scdd_core_float PUBLIC SCDD_USE_FLOAT)
  # scdd::scdd: the precision SCDD_USE_FLOAT asks for (a generated folder's option) when the package
  # is found, double by default
  if(SCDD_USE_FLOAT)
    add_library(scdd::scdd ALIAS scdd_core_float)
  else()
    add_library(scdd::scdd ALIAS scdd_core_double)
  endif()
endif()

# the generator runs at build time: check once per interpreter, at configure time, that it can
# run it (Python 3.11+, numpy), so that a missing module is a message here, not a traceback later.
# Sets ${result} to 1 when it can, else to the reason.
function(_scdd_python_runs python result)
  string(MAKE_C_IDENTIFIER "${python}" key)
  if(NOT EXISTS "${python}")  # before the cached verdict: an interpreter removed since
    set(${result} "no such file" PARENT_SCOPE)
    return()
  endif()
  if(DEFINED _SCDD_PYTHON_OK_${key})
    set(${result} 1 PARENT_SCOPE)
    return()
  endif()
  execute_process(
    COMMAND ${CMAKE_COMMAND} -E env "PYTHONPATH=${SCDD_DATA_DIR}/tools"
            "${python}" -c "import sys; assert sys.version_info >= (3, 11), 'Python 3.11 or newer is needed, this is ' + sys.version.split()[0]; import scdd.generator.codegen"
    RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE err)
  if(NOT rc EQUAL 0)
    string(STRIP "${err}" err)
    string(REGEX REPLACE "^.*\n" "" last "${err}")  # the exception's line
    set(${result} "${last}" PARENT_SCOPE)
    return()
  endif()
  set(_SCDD_PYTHON_OK_${key} 1 CACHE INTERNAL "")
  set(${result} 1 PARENT_SCOPE)
endfunction()

# the interpreter of the generator: SCDD_PYTHON_EXECUTABLE when given, else the one that built the
# install while it still runs the generator, else find_package(Python3)'s; a message says which
function(_scdd_python target out)
  set(hint "Set SCDD_PYTHON_EXECUTABLE to a Python 3.11+ with numpy (e.g. -DSCDD_PYTHON_EXECUTABLE=/path/to/venv/bin/python).")
  if(SCDD_PYTHON_EXECUTABLE)
    _scdd_python_runs("${SCDD_PYTHON_EXECUTABLE}" ok)
    if(NOT ok EQUAL 1)
      message(FATAL_ERROR "scdd_add_robot(${target}): the Python interpreter ${SCDD_PYTHON_EXECUTABLE} "
                          "(SCDD_PYTHON_EXECUTABLE) cannot run the scdd generator: ${ok}\n${hint}")
    endif()
    set(${out} "${SCDD_PYTHON_EXECUTABLE}" PARENT_SCOPE)
    return()
  endif()
  set(why "")
  if(SCDD_INSTALL_PYTHON)
    _scdd_python_runs("${SCDD_INSTALL_PYTHON}" ok)
    if(ok EQUAL 1)
      if(NOT _SCDD_PYTHON_TOLD)
        message(STATUS "scdd: the generator runs with ${SCDD_INSTALL_PYTHON}, the interpreter that built "
                       "the install (SCDD_PYTHON_EXECUTABLE chooses another)")
        set(_SCDD_PYTHON_TOLD 1 CACHE INTERNAL "")
      endif()
      set(${out} "${SCDD_INSTALL_PYTHON}" PARENT_SCOPE)
      return()
    endif()
    set(why " (the interpreter that built the install, ${SCDD_INSTALL_PYTHON}, cannot: ${ok})")
  endif()
  find_package(Python3 COMPONENTS Interpreter)
  if(NOT Python3_EXECUTABLE)
    message(FATAL_ERROR "scdd_add_robot(${target}): no Python interpreter found to run the scdd generator${why}.\n${hint}")
  endif()
  _scdd_python_runs("${Python3_EXECUTABLE}" ok)
  if(NOT ok EQUAL 1)
    message(FATAL_ERROR "scdd_add_robot(${target}): the Python interpreter ${Python3_EXECUTABLE} cannot run the "
                        "scdd generator: ${ok}${why}\n${hint}")
  endif()
  if(NOT _SCDD_PYTHON_TOLD)
    message(STATUS "scdd: the generator runs with ${Python3_EXECUTABLE}${why}")
    set(_SCDD_PYTHON_TOLD 1 CACHE INTERNAL "")
  endif()
  set(${out} "${Python3_EXECUTABLE}" PARENT_SCOPE)
endfunction()

# scdd_add_robot(<target> <description.toml> [FLOAT] [PREFIX name] [METHODS m ...] [N_EK n]): generates the
# robot's C at build time into the build tree (again when the description or the installed generator
# changes) and adds the static library <target>, linked to the core in the chosen precision. PREFIX:
# the symbol prefix (default: <target>); METHODS: the direct-dynamics methods to carry (scdd, paper,
# lda, kkt; default all), as scdd gen --methods; N_EK: elastic coordinates per chain (default 1), as
# scdd gen --n-ek.
function(scdd_add_robot target description)
  cmake_parse_arguments(ARG "FLOAT" "PREFIX;N_EK" "METHODS" ${ARGN})
  if(ARG_UNPARSED_ARGUMENTS)
    message(FATAL_ERROR "scdd_add_robot(${target}): unknown arguments ${ARG_UNPARSED_ARGUMENTS} "
                        "(allowed: FLOAT, PREFIX name, METHODS m ..., N_EK n)")
  endif()
  set(n_ek_arg)
  if(DEFINED ARG_N_EK OR "N_EK" IN_LIST ARG_KEYWORDS_MISSING_VALUES)
    if(NOT ARG_N_EK MATCHES "^[1-9][0-9]?$" OR ARG_N_EK GREATER 64)
      message(FATAL_ERROR "scdd_add_robot(${target}): N_EK '${ARG_N_EK}': the elastic coordinates per chain, "
                          "an integer from 1 to 64")
    endif()
    set(n_ek_arg --n-ek ${ARG_N_EK})
  endif()
  set(methods_arg)
  if(ARG_METHODS)
    string(REPLACE ";" "," methods "${ARG_METHODS}")
    set(methods_arg --methods ${methods})
  endif()
  set(prefix ${target})
  if(ARG_PREFIX)
    set(prefix ${ARG_PREFIX})
  endif()
  get_filename_component(desc "${description}" ABSOLUTE)
  if(NOT EXISTS "${desc}")
    message(FATAL_ERROR "scdd_add_robot(${target}): no robot description ${desc}")
  endif()
  _scdd_python(${target} python)
  # the installed generator's own files: a new generator regenerates the robot. CONFIGURE_DEPENDS:
  # a build first globs again and reconfigures when the list changed (a newer install that adds,
  # moves or removes a module), so no rule depends on a file that is gone
  file(GLOB_RECURSE generator LIST_DIRECTORIES false CONFIGURE_DEPENDS
       "${SCDD_DATA_DIR}/tools/*.py" "${SCDD_DATA_DIR}/tools/*.j2" "${SCDD_DATA_DIR}/tools/*.c"
       "${SCDD_DATA_DIR}/tools/*.h" "${SCDD_DATA_DIR}/tools/*.toml")
  list(FILTER generator EXCLUDE REGEX "/__pycache__/")
  set(out "${CMAKE_CURRENT_BINARY_DIR}/scdd_gen/${target}")
  set(srcs "${out}/${prefix}.c" "${out}/${prefix}_kernels.c")
  add_custom_command(
    OUTPUT ${srcs} "${out}/${prefix}.h" "${out}/${prefix}_kernels.h"
    COMMAND ${CMAKE_COMMAND} -E env "PYTHONPATH=${SCDD_DATA_DIR}/tools" PYTHONDONTWRITEBYTECODE=1
            "${python}" -m scdd gen "${desc}" -o "${out}" --prefix ${prefix} ${methods_arg} ${n_ek_arg} --force
    DEPENDS "${desc}" ${generator}
    COMMENT "scdd gen ${description} (${target})")
  add_library(${target} STATIC ${srcs})
  target_include_directories(${target} PUBLIC "${out}")
  target_compile_options(${target} PRIVATE $<$<C_COMPILER_ID:GNU,Clang,AppleClang>:-fno-math-errno>)
  set_target_properties(${target} PROPERTIES C_STANDARD 99 C_STANDARD_REQUIRED ON C_EXTENSIONS OFF)
  if(ARG_FLOAT)
    target_link_libraries(${target} PUBLIC scdd::float)
  else()
    target_link_libraries(${target} PUBLIC scdd::double)
  endif()
endfunction()
