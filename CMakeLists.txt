# dsguide's native core (C++17 + nanobind), built by scikit-build-core during `pip install .`.
# Without a C++ compiler (or with -Ccmake.define.DSGUIDE_NATIVE=OFF) only the pure-Python package is
# installed and dsguide uses its Python implementation (`dsguide info` says which backend is active).
cmake_minimum_required(VERSION 3.18...3.30)
project(${SKBUILD_PROJECT_NAME} VERSION ${SKBUILD_PROJECT_VERSION} LANGUAGES NONE)

option(DSGUIDE_NATIVE "Build the native core" ON)
include(CheckLanguage)
check_language(CXX)

if(NOT DSGUIDE_NATIVE)
  message(STATUS "dsguide: the native core is disabled (DSGUIDE_NATIVE=OFF): pure-Python install")
elseif(NOT CMAKE_CXX_COMPILER)
  message(WARNING "dsguide: no C++ compiler found: the native core is not built; dsguide runs on its Python implementation")
else()
  enable_language(CXX)
  set(CMAKE_CXX_STANDARD 17)
  set(CMAKE_CXX_STANDARD_REQUIRED ON)
  if(NOT CMAKE_BUILD_TYPE)
    set(CMAKE_BUILD_TYPE Release)
  endif()
  find_package(Python 3.11 COMPONENTS Interpreter Development.Module REQUIRED)
  find_package(Threads REQUIRED)
  find_package(nanobind CONFIG REQUIRED)
  nanobind_add_module(_core NB_STATIC src/native/core.cpp src/native/bind_models.cpp src/native/bind_controllers.cpp
                      src/native/bind_devices.cpp src/native/bind_loop.cpp src/native/bind_trial.cpp)
  target_include_directories(_core PRIVATE src/native)
  target_link_libraries(_core PRIVATE Threads::Threads ${CMAKE_DL_LIBS})  # dlopen: the Force Dimension SDK, loaded at run time
  # the same floating-point operations as the Python reference: no fused multiply-add contraction
  target_compile_options(_core PRIVATE -O3 -ffp-contract=off -Wall -Wextra)
  install(TARGETS _core LIBRARY DESTINATION dsguide)
endif()
