cmake_minimum_required(VERSION 3.18)
project(flexdlcc LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release)
endif()

option(FLEXDLCC_BUILD_PYTHON "Build the pybind11 extension flexdlcc._core" ON)
option(FLEXDLCC_BUILD_TESTS "Build the C++ unit tests (GoogleTest)" OFF)
option(FLEXDLCC_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)

# Eigen: the cmeel-eigen wheel (build requirement) installs Eigen3Config.cmake under
# <site-packages>/cmeel.prefix; fall back to a system Eigen.
find_package(Python COMPONENTS Interpreter QUIET)
if(Python_Interpreter_FOUND)
  execute_process(
    COMMAND "${Python_EXECUTABLE}" -c
      "import sys, os; print(';'.join(os.path.join(p, 'cmeel.prefix') for p in sys.path if p and os.path.isdir(os.path.join(p, 'cmeel.prefix'))))"
    OUTPUT_VARIABLE _cmeel_prefixes OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET)
  if(_cmeel_prefixes)
    list(APPEND CMAKE_PREFIX_PATH ${_cmeel_prefixes})
  endif()
endif()
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
message(STATUS "flexdlcc: Eigen ${Eigen3_VERSION} from ${Eigen3_DIR}")

if(FLEXDLCC_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=all)
  add_link_options(-fsanitize=address,undefined)
endif()

add_library(flexdlcc_core STATIC
  cpp/src/model.cpp
  cpp/src/dynamics.cpp
  cpp/src/discretisation.cpp
  cpp/src/simulation.cpp
  cpp/src/transition.cpp
  cpp/src/lp_assembly.cpp
  cpp/src/hessian.cpp
)
target_include_directories(flexdlcc_core PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/cpp/include)
target_link_libraries(flexdlcc_core PUBLIC Eigen3::Eigen)
if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
  target_compile_options(flexdlcc_core PRIVATE -Wall -Wextra)
endif()

if(FLEXDLCC_BUILD_PYTHON)
  find_package(Python COMPONENTS Interpreter Development.Module REQUIRED)
  find_package(pybind11 CONFIG REQUIRED)
  pybind11_add_module(_core MODULE
    cpp/bindings/module.cpp
    cpp/bindings/expose_model.cpp
    cpp/bindings/expose_dynamics.cpp
    cpp/bindings/expose_discretisation.cpp
    cpp/bindings/expose_lp.cpp
    cpp/bindings/expose_simulation.cpp
  )
  target_link_libraries(_core PRIVATE flexdlcc_core)
  install(TARGETS _core DESTINATION flexdlcc)
endif()

if(FLEXDLCC_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  add_executable(flexdlcc_tests
    tests/cpp/test_model.cpp
    tests/cpp/test_dynamics.cpp
    tests/cpp/test_discretisation.cpp
    tests/cpp/test_lp_assembly.cpp
    tests/cpp/test_transition.cpp
  )
  target_link_libraries(flexdlcc_tests PRIVATE flexdlcc_core GTest::gtest GTest::gtest_main)
  if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
    # Test builds keep assertions (Eigen's bounds and size checks) on in the core as well,
    # whatever the build type: an out-of-range access then aborts the test instead of passing.
    target_compile_options(flexdlcc_core PRIVATE -UNDEBUG)
    target_compile_options(flexdlcc_tests PRIVATE -UNDEBUG -Wall -Wextra)
  endif()
  include(GoogleTest)
  gtest_discover_tests(flexdlcc_tests DISCOVERY_TIMEOUT 60)
endif()
