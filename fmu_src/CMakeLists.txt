# The DOB-CBF filter in C: the compiled core the Python package binds to (libdobcbf_core, no
# FMI dependency), C FMUs of the filter and its plants (FMI 2.0 and 3.0 co-simulation), the QP
# solver as a shared library for the Python cross-checks, and the step benchmark.
#
#   cmake -S fmu_src -B build/fmu && cmake --build build/fmu
#
# produces build/fmu/libdobcbf_core.so, build/fmu/fmus/fmi2/<Model>.fmu and
# build/fmu/fmus/fmi3/<Model>.fmu. -DDOBCBF_BUILD_FMUS=OFF builds the core alone (what
# `pip install` does: no FMI headers needed).
cmake_minimum_required(VERSION 3.16)
project(dobcbf_fmus C)

set(CMAKE_C_STANDARD 99)
set(CMAKE_C_STANDARD_REQUIRED ON)
set(CMAKE_C_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()
set(CMAKE_C_VISIBILITY_PRESET hidden)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
add_compile_options(-Wall -Wextra -Wpedantic -Werror)

# x86-64 Linux: link libm's functions at their GLIBC_2.2.5 versions (glibc_compat.h), so every
# binary needs glibc >= 2.17 only (tests/fmu/test_glibc_baseline.py).
if(CMAKE_SYSTEM_NAME STREQUAL "Linux" AND CMAKE_SYSTEM_PROCESSOR MATCHES "^(x86_64|AMD64|amd64)$")
  add_compile_options(-include ${CMAKE_CURRENT_SOURCE_DIR}/src/glibc_compat.h)
endif()

option(DOBCBF_BUILD_FMUS "Build the FMUs, the QP test library and the benchmark (needs the FMI headers)" ON)

set(SRC ${CMAKE_CURRENT_SOURCE_DIR}/src)
set(COMMON_SOURCES fmu_common.c model_common.c dobcbf_math.c qp.c robust.c loop_bounds.c
                   unicycle_robust.c)
set(COMMON_HEADERS fmu_common.h model.h dobcbf_math.h qp.h robust.h loop_bounds.h
                   unicycle_robust.h)

# The compiled core: only the dobcbf_core_* API of dobcbf_core.h is exported (dobcbf/core.py).
add_library(dobcbf_core SHARED ${SRC}/core_api.c ${SRC}/dobcbf_math.c ${SRC}/qp.c ${SRC}/robust.c
            ${SRC}/loop_bounds.c ${SRC}/unicycle_robust.c)
target_compile_definitions(dobcbf_core PRIVATE DOBCBF_CORE_BUILD)
target_link_libraries(dobcbf_core PRIVATE m)
if(NOT APPLE)
  target_link_options(dobcbf_core PRIVATE -static-libgcc -Wl,--no-undefined)
endif()

if(NOT DOBCBF_BUILD_FMUS)
  return()
endif()

# The FMI headers are the standard's, provided by the importing tool (here fmpy's copy). Found
# through the first Python on PATH (then CMake's own search) that imports fmpy;
# -DFMI_HEADERS_DIR=<dir> overrides.
set(FMI_HEADERS_DIR "" CACHE PATH "Directory holding fmi2Functions.h and fmi3Functions.h")
if(NOT FMI_HEADERS_DIR)
  set(_candidates)
  if(Python3_EXECUTABLE)
    list(APPEND _candidates ${Python3_EXECUTABLE})
  endif()
  find_program(_path_python3 NAMES python3 NO_CACHE)
  find_program(_path_python NAMES python NO_CACHE)
  list(APPEND _candidates ${_path_python3} ${_path_python})
  if(NOT Python3_EXECUTABLE)
    set(Python3_FIND_VIRTUALENV FIRST)
    find_package(Python3 COMPONENTS Interpreter QUIET)
    if(Python3_FOUND)
      list(APPEND _candidates ${Python3_EXECUTABLE})
    endif()
  endif()
  foreach(_py ${_candidates})
    if(_py AND NOT FMI_HEADERS_DIR)
      execute_process(
        COMMAND ${_py} -c
                "import fmpy, os; print(os.path.join(os.path.dirname(fmpy.__file__), 'c-code'))"
        OUTPUT_VARIABLE _fmpy_headers OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET
        RESULT_VARIABLE _fmpy_rc)
      if(_fmpy_rc EQUAL 0 AND EXISTS "${_fmpy_headers}/fmi2Functions.h")
        message(STATUS "FMI headers: ${_fmpy_headers} (fmpy of ${_py})")
        set(FMI_HEADERS_DIR "${_fmpy_headers}" CACHE PATH
            "Directory holding fmi2Functions.h and fmi3Functions.h" FORCE)
      endif()
    endif()
  endforeach()
endif()
if(NOT EXISTS "${FMI_HEADERS_DIR}/fmi2Functions.h" OR NOT EXISTS "${FMI_HEADERS_DIR}/fmi3Functions.h")
  message(FATAL_ERROR "FMI headers not found in '${FMI_HEADERS_DIR}': no Python on PATH imports "
                      "fmpy; pass -DFMI_HEADERS_DIR=<dir with fmi2Functions.h and "
                      "fmi3Functions.h> (fmpy ships them in fmpy/c-code), or "
                      "-DDOBCBF_BUILD_FMUS=OFF to build the core library alone")
endif()

# Platform folder names of FMI 2.0 (binaries/linux64) and FMI 3.0 (binaries/x86_64-linux).
if(CMAKE_SYSTEM_PROCESSOR MATCHES "^(x86_64|AMD64|amd64)$")
  set(_arch x86_64)
elseif(CMAKE_SYSTEM_PROCESSOR MATCHES "^(aarch64|arm64)$")
  set(_arch aarch64)
else()
  set(_arch ${CMAKE_SYSTEM_PROCESSOR})
endif()
if(APPLE)
  set(FMI2_PLATFORM darwin64)
  set(FMI3_PLATFORM ${_arch}-darwin)
else()
  set(FMI2_PLATFORM linux64)
  set(FMI3_PLATFORM ${_arch}-linux)
endif()

# The QP solver alone, with its entry points exported, for ctypes (tests/fmu/qp_lib.py).
add_library(dobcbf_qp SHARED ${SRC}/qp.c ${SRC}/robust.c ${SRC}/loop_bounds.c
            ${SRC}/unicycle_robust.c)
target_compile_definitions(dobcbf_qp PRIVATE DOBCBF_QP_EXPORT)
target_link_libraries(dobcbf_qp PRIVATE m)
target_link_options(dobcbf_qp PRIVATE -static-libgcc)

# add_fmu(<Model> filter|plant): both FMI versions of one model.
function(add_fmu MODEL KIND)
  set(model_dir ${CMAKE_CURRENT_SOURCE_DIR}/models/${MODEL})
  set(c_files ${COMMON_SOURCES} ${KIND}_fmu.c)
  set(h_files ${COMMON_HEADERS} ${KIND}_fmu.h ${KIND}_model.h)

  add_executable(xmlgen_${MODEL} ${SRC}/xmlgen.c)
  target_include_directories(xmlgen_${MODEL} PRIVATE ${SRC} ${model_dir})
  target_compile_definitions(xmlgen_${MODEL} PRIVATE DOBCBF_XMLGEN)
  target_link_libraries(xmlgen_${MODEL} PRIVATE m)

  foreach(V 2 3)
    set(stage ${CMAKE_BINARY_DIR}/stage/fmi${V}/${MODEL})
    set(target ${MODEL}_fmi${V})
    set(abs_sources ${SRC}/fmi${V}_wrapper.c ${model_dir}/model.c)
    foreach(f ${c_files})
      list(APPEND abs_sources ${SRC}/${f})
    endforeach()
    # fmu_token.h: the instantiation token xmlgen derives from the variable table (model.h).
    set(token_dir ${CMAKE_BINARY_DIR}/generated/fmi${V}/${MODEL})
    add_custom_command(OUTPUT ${token_dir}/fmu_token.h
      COMMAND ${CMAKE_COMMAND} -E make_directory ${token_dir}
      COMMAND xmlgen_${MODEL} token ${token_dir}/fmu_token.h
      DEPENDS xmlgen_${MODEL})
    add_library(${target} SHARED ${abs_sources} ${token_dir}/fmu_token.h)
    set_target_properties(${target} PROPERTIES
      OUTPUT_NAME ${MODEL} PREFIX ""
      LIBRARY_OUTPUT_DIRECTORY ${stage}/binaries/${FMI${V}_PLATFORM})
    target_include_directories(${target} PRIVATE ${SRC} ${model_dir} ${token_dir} ${FMI_HEADERS_DIR})
    target_link_libraries(${target} PRIVATE m)
    target_link_options(${target} PRIVATE -static-libgcc)

    # sources/: everything `fmpy compile` (or any importer) needs to rebuild the binary.
    set(copied)
    set(source_names fmi${V}_wrapper.c model.c ${c_files})
    foreach(f fmi${V}_wrapper.c ${c_files} ${h_files})
      add_custom_command(OUTPUT ${stage}/sources/${f}
        COMMAND ${CMAKE_COMMAND} -E copy_if_different ${SRC}/${f} ${stage}/sources/${f}
        DEPENDS ${SRC}/${f})
      list(APPEND copied ${stage}/sources/${f})
    endforeach()
    foreach(f model.c config.h variables.h)
      add_custom_command(OUTPUT ${stage}/sources/${f}
        COMMAND ${CMAKE_COMMAND} -E copy_if_different ${model_dir}/${f} ${stage}/sources/${f}
        DEPENDS ${model_dir}/${f})
      list(APPEND copied ${stage}/sources/${f})
    endforeach()
    add_custom_command(OUTPUT ${stage}/sources/fmu_token.h
      COMMAND ${CMAKE_COMMAND} -E copy_if_different ${token_dir}/fmu_token.h
              ${stage}/sources/fmu_token.h
      DEPENDS ${token_dir}/fmu_token.h)
    list(APPEND copied ${stage}/sources/fmu_token.h)

    set(xml ${stage}/modelDescription.xml)
    if(V EQUAL 2)
      add_custom_command(OUTPUT ${xml}
        COMMAND xmlgen_${MODEL} fmi2 ${xml} ${source_names}
        DEPENDS xmlgen_${MODEL})
      set(generated ${xml})
    else()
      add_custom_command(OUTPUT ${xml} ${stage}/sources/buildDescription.xml
        COMMAND xmlgen_${MODEL} fmi3 ${xml}
        COMMAND xmlgen_${MODEL} build ${stage}/sources/buildDescription.xml ${source_names}
        DEPENDS xmlgen_${MODEL})
      set(generated ${xml} ${stage}/sources/buildDescription.xml)
    endif()

    set(fmu ${CMAKE_BINARY_DIR}/fmus/fmi${V}/${MODEL}.fmu)
    add_custom_command(OUTPUT ${fmu}
      COMMAND ${CMAKE_COMMAND} -E make_directory ${CMAKE_BINARY_DIR}/fmus/fmi${V}
      COMMAND ${CMAKE_COMMAND} -E rm -f ${fmu}
      COMMAND ${CMAKE_COMMAND} -E tar cf ${fmu} --format=zip binaries modelDescription.xml sources
      WORKING_DIRECTORY ${stage}
      DEPENDS ${target} ${generated} ${copied})
    add_custom_target(${target}_fmu ALL DEPENDS ${fmu})
  endforeach()
endfunction()

add_fmu(Unicycle plant)
add_fmu(Quadrotor2D plant)
add_fmu(DobCbfUnicycle filter)
add_fmu(DobCbfQuadrotor2D filter)

# Step benchmark: loads a built filter FMU (FMI 2.0) and times set inputs / get u_safe / doStep.
set(BENCH_SOURCE ${CMAKE_CURRENT_SOURCE_DIR}/../benchmarks/fmu_step.c)
if(EXISTS ${BENCH_SOURCE})
  add_executable(fmu_step_bench ${BENCH_SOURCE})
  target_include_directories(fmu_step_bench PRIVATE ${FMI_HEADERS_DIR})
  target_link_libraries(fmu_step_bench PRIVATE ${CMAKE_DL_LIBS} m)
endif()
