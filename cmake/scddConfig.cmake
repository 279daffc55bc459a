# scdd's CMake package: the core libraries and scdd_add_robot.
#   find_package(scdd REQUIRED)            (CMAKE_PREFIX_PATH = the install prefix)
#   scdd_add_robot(my_robot robots/my_robot.toml [FLOAT] [PREFIX name] [METHODS scdd lda ...] [N_EK n])
#   target_link_libraries(firmware PRIVATE my_robot)
# Targets: scdd::double, scdd::float (the core in each precision), scdd::scdd (= scdd::double).
include("${CMAKE_CURRENT_LIST_DIR}/scddTargets.cmake")
if(NOT TARGET scdd::scdd)
  add_library(scdd::scdd INTERFACE IMPORTED)
  set_target_properties(scdd::scdd PROPERTIES INTERFACE_LINK_LIBRARIES scdd::double)
endif()

get_filename_component(SCDD_DATA_DIR "${CMAKE_CURRENT_LIST_DIR}/../../../share/scdd" ABSOLUTE)
set(SCDD_PYTHON_EXECUTABLE "" CACHE FILEPATH
    "a Python 3.11+ with numpy that runs the scdd generator (default: the one find_package(Python3) finds)")

# the generator runs at build time: check once per interpreter, at configure time, that it can
# run it (Python 3.11+, numpy), so that a missing module is a message here, not a traceback later
function(_scdd_check_python python target)
  string(MAKE_C_IDENTIFIER "${python}" key)
  if(DEFINED _SCDD_PYTHON_OK_${key})
    return()
  endif()
  execute_process(
    COMMAND ${CMAKE_COMMAND} -E env "PYTHONPATH=${SCDD_DATA_DIR}/tools"
            "${python}" -c "import sys; assert sys.version_info >= (3, 11), 'Python 3.11 or newer is needed, this is ' + sys.version.split()[0]; import scdd.generator.codegen"
    RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE err)
  if(NOT rc EQUAL 0)
    string(STRIP "${err}" err)
    string(REGEX REPLACE "^.*\n" "" last "${err}")  # the exception's line
    message(FATAL_ERROR "scdd_add_robot(${target}): the Python interpreter ${python} cannot run the scdd "
                        "generator: ${last}\nSet SCDD_PYTHON_EXECUTABLE to a Python 3.11+ with numpy "
                        "(e.g. -DSCDD_PYTHON_EXECUTABLE=/path/to/venv/bin/python).")
  endif()
  set(_SCDD_PYTHON_OK_${key} 1 CACHE INTERNAL "")
endfunction()

# scdd_add_robot(<target> <description.toml> [FLOAT] [PREFIX name] [METHODS m ...] [N_EK n]): generates the
# robot's C at build time (again when the description changes) into the build tree and adds the
# static library <target>, linked to the core in the chosen precision. PREFIX: the symbol prefix
# (default: <target>); METHODS: the direct-dynamics methods to carry (scdd, paper, lda, kkt;
# default all), as scdd gen --methods; N_EK: elastic coordinates per chain (default 1), as scdd gen --n-ek.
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
  set(python "${SCDD_PYTHON_EXECUTABLE}")
  if(NOT python)
    find_package(Python3 COMPONENTS Interpreter REQUIRED)
    set(python "${Python3_EXECUTABLE}")
  endif()
  _scdd_check_python("${python}" ${target})
  set(out "${CMAKE_CURRENT_BINARY_DIR}/scdd_gen/${target}")
  set(srcs "${out}/${prefix}.c" "${out}/${prefix}_kernels.c")
  add_custom_command(
    OUTPUT ${srcs} "${out}/${prefix}.h" "${out}/${prefix}_kernels.h"
    COMMAND ${CMAKE_COMMAND} -E env "PYTHONPATH=${SCDD_DATA_DIR}/tools"
            "${python}" -m scdd gen "${desc}" -o "${out}" --prefix ${prefix} ${methods_arg} ${n_ek_arg} --force
    DEPENDS "${desc}"
    COMMENT "scdd gen ${description} (${target})")
  add_library(${target} STATIC ${srcs})
  target_include_directories(${target} PUBLIC "${out}")
  if(ARG_FLOAT)
    target_link_libraries(${target} PUBLIC scdd::float)
  else()
    target_link_libraries(${target} PUBLIC scdd::double)
  endif()
endfunction()
