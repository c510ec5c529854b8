# pcckit C runtime: static and shared library for one generated model, plus examples.
#   cmake -S runtime -B build [-DPCC_MODEL_DIR=path/to/generated/model] [-DPCC_FLOAT=ON]
#   cmake --build build
cmake_minimum_required(VERSION 3.16)
project(pcckit C)

set(PCC_MODEL_DIR "${CMAKE_CURRENT_SOURCE_DIR}/../generated/hku-triple" CACHE PATH "generated model folder")
option(PCC_FLOAT "build the single-precision runtime" OFF)
option(PCC_SANITIZE "build with address and undefined-behaviour sanitizers" OFF)

set(CMAKE_C_STANDARD 99)
set(CMAKE_C_STANDARD_REQUIRED ON)
set(CMAKE_C_EXTENSIONS OFF)
include(CheckCCompilerFlag)
# exported functions of the shared library are not interposed: lets the compiler call them directly
check_c_compiler_flag(-fno-semantic-interposition PCC_HAVE_NO_INTERPOSITION)

if(PCC_FLOAT)
  set(PCC_PRECISION float)
else()
  set(PCC_PRECISION double)
endif()

set(PCC_SOURCES src/pcckit.c src/pcc_control.c ${PCC_MODEL_DIR}/pcc_functions_${PCC_PRECISION}.c
                ${PCC_MODEL_DIR}/pcc_lanes_${PCC_PRECISION}.c ${PCC_MODEL_DIR}/pcc_estimator_${PCC_PRECISION}.c)
# The batch IK evaluates several targets at once (pcc_lanes_<precision>.c). On x86 the same file is
# compiled a second time for AVX2 with the suffix _avx2, and the CPU chooses at run time; no fused
# multiply-adds anywhere, so both give the scalar code's results bit for bit.
check_c_compiler_flag(-ffp-contract=off PCC_HAVE_FP_CONTRACT)
set(PCC_LANE_DEFINES PCC_WITH_LANES=1 PCC_WITH_ESTIMATOR=1)
if(CMAKE_SYSTEM_PROCESSOR MATCHES "^(x86_64|AMD64|amd64|i.86)$")
  check_c_compiler_flag(-mavx2 PCC_HAVE_AVX2)
endif()
if(PCC_HAVE_AVX2)
  add_library(pcckit_lanes_avx2 OBJECT ${PCC_MODEL_DIR}/pcc_lanes_${PCC_PRECISION}.c)
  target_include_directories(pcckit_lanes_avx2 PRIVATE ${PCC_MODEL_DIR})
  target_compile_definitions(pcckit_lanes_avx2 PRIVATE PCC_LANES_SUFFIX=_avx2)
  target_compile_options(pcckit_lanes_avx2 PRIVATE -mavx2 -ffp-contract=off -pedantic -Wall -Wextra -Werror
                         "$<$<CONFIG:Release>:-O3>")
  set_target_properties(pcckit_lanes_avx2 PROPERTIES POSITION_INDEPENDENT_CODE ON)
  list(APPEND PCC_LANE_DEFINES PCC_LANES_AVX2=1)
  set(PCC_LANE_OBJECTS $<TARGET_OBJECTS:pcckit_lanes_avx2>)
endif()
set_source_files_properties(src/pcckit.c PROPERTIES COMPILE_DEFINITIONS "${PCC_LANE_DEFINES}")
set_source_files_properties(${PCC_MODEL_DIR}/pcc_lanes_${PCC_PRECISION}.c PROPERTIES COMPILE_OPTIONS "$<$<CONFIG:Release>:-O3>")
# The solvers' small dense loops (6x6 LDL^T, LM bookkeeping) run faster at -O2 with unrolling than
# at -O3 (about 14 % on the IK benchmark, scripts/bench_c.py); the generated code stays at -O3.
set_source_files_properties(src/pcckit.c PROPERTIES COMPILE_OPTIONS "$<$<CONFIG:Release>:-O2;-funroll-loops>")
# OSQP's embedded library and the generated QP workspace (third-party code: built without -Werror)
file(GLOB PCC_QP_SOURCES ${PCC_MODEL_DIR}/qp/src/*.c)
list(APPEND PCC_QP_SOURCES ${PCC_MODEL_DIR}/qp_${PCC_PRECISION}/pccqp_workspace.c)
set(PCC_QP_INCLUDES ${PCC_MODEL_DIR}/qp_${PCC_PRECISION} ${PCC_MODEL_DIR}/qp/inc/public ${PCC_MODEL_DIR}/qp/inc/private)
add_library(pcckit_qp OBJECT ${PCC_QP_SOURCES})
target_include_directories(pcckit_qp PRIVATE ${PCC_QP_INCLUDES})
set_target_properties(pcckit_qp PROPERTIES POSITION_INDEPENDENT_CODE ON)
target_compile_options(pcckit_qp PRIVATE -w)
check_c_compiler_flag(-fsingle-precision-constant PCC_HAVE_SINGLE_CONSTANTS)
if(PCC_FLOAT AND PCC_HAVE_SINGLE_CONSTANTS)
  # OSQP's sources write unsuffixed constants; keep its float build in single precision
  target_compile_options(pcckit_qp PRIVATE -fsingle-precision-constant)
  target_compile_definitions(pcckit_qp PRIVATE PCC_FLOAT)
endif()
set(PCC_WARNINGS -pedantic -Wall -Wextra -Werror)
if(PCC_FLOAT)
  list(APPEND PCC_WARNINGS -Wdouble-promotion)
endif()

foreach(kind STATIC SHARED)
  string(TOLOWER ${kind} suffix)
  add_library(pcckit_${suffix} ${kind} ${PCC_SOURCES} $<TARGET_OBJECTS:pcckit_qp> ${PCC_LANE_OBJECTS})
  set_target_properties(pcckit_${suffix} PROPERTIES OUTPUT_NAME pcckit_${PCC_PRECISION})
  target_include_directories(pcckit_${suffix} PUBLIC include ${PCC_MODEL_DIR} PRIVATE ${PCC_QP_INCLUDES})
  target_compile_options(pcckit_${suffix} PRIVATE ${PCC_WARNINGS})
  if(PCC_HAVE_FP_CONTRACT)
    target_compile_options(pcckit_${suffix} PRIVATE -ffp-contract=off)
  endif()
  if(PCC_FLOAT)
    target_compile_definitions(pcckit_${suffix} PUBLIC PCC_FLOAT)
  endif()
  target_link_libraries(pcckit_${suffix} PUBLIC m)
  if(kind STREQUAL SHARED)
    set_target_properties(pcckit_${suffix} PROPERTIES POSITION_INDEPENDENT_CODE ON)
    if(PCC_HAVE_NO_INTERPOSITION)
      target_compile_options(pcckit_${suffix} PRIVATE -fno-semantic-interposition)
    endif()
  endif()
  if(PCC_SANITIZE)
    target_compile_options(pcckit_${suffix} PUBLIC -fsanitize=address,undefined -fno-sanitize-recover=all -g)
    target_link_options(pcckit_${suffix} PUBLIC -fsanitize=address,undefined)
  endif()
endforeach()

add_executable(pcckit_example examples/example.c)
target_compile_options(pcckit_example PRIVATE ${PCC_WARNINGS})
target_link_libraries(pcckit_example PRIVATE pcckit_static)

add_executable(pcckit_bench examples/bench.c)
target_compile_options(pcckit_bench PRIVATE ${PCC_WARNINGS})
target_link_libraries(pcckit_bench PRIVATE pcckit_static)

# Rod statics (double only), for models whose file has a [mechanics] table: -DPCC_STATICS=ON.
# Its generated functions are long straight-line code, built at -O1 (pcckit.native.cbuild does the same).
option(PCC_STATICS "build the rod statics library (pcc_statics.h)" OFF)
if(PCC_STATICS)
  if(NOT EXISTS ${PCC_MODEL_DIR}/pcc_statics_functions.c)
    message(FATAL_ERROR "${PCC_MODEL_DIR} has no statics: its model file has no [mechanics] table")
  endif()
  add_library(pcckit_statics STATIC src/pcc_statics.c ${PCC_MODEL_DIR}/pcc_statics_functions.c)
  target_include_directories(pcckit_statics PUBLIC include ${PCC_MODEL_DIR})
  target_compile_options(pcckit_statics PRIVATE ${PCC_WARNINGS} -O1)
  target_link_libraries(pcckit_statics PUBLIC m)
endif()
