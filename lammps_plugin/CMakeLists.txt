cmake_minimum_required(VERSION 3.16)
project(pyrotsph_plugin LANGUAGES CXX)

# The plugin must be built against the *pinned PyPI wheel* headers and its MPI (mpich wheel):
# find_package(LAMMPS) is broken for that wheel, and a system MPI/LAMMPS would load but
# return garbage (shared/LAMMPS_NOTES.md). So ask the Python that runs the build.
find_package(Python COMPONENTS Interpreter REQUIRED)
execute_process(
  COMMAND "${Python_EXECUTABLE}" -c "import importlib.util,os;s=importlib.util.find_spec('lammps');print(os.path.dirname(s.origin))"
  OUTPUT_VARIABLE LAMMPS_PY_DIR OUTPUT_STRIP_TRAILING_WHITESPACE RESULT_VARIABLE _rc)
if(NOT _rc EQUAL 0 OR NOT EXISTS "${LAMMPS_PY_DIR}/include/lammps/pair.h")
  message(FATAL_ERROR "pyrotsph: cannot find the LAMMPS wheel headers (looked in '${LAMMPS_PY_DIR}/include/lammps'). Install lammps==2025.7.22.4.0 from PyPI.")
endif()
execute_process(
  COMMAND "${Python_EXECUTABLE}" -c "import importlib.metadata as m;f=[p for p in m.files('mpich') if str(p).endswith('include/mpi.h')][0];import os;print(os.path.dirname(f.locate()))"
  OUTPUT_VARIABLE MPICH_INCLUDE OUTPUT_STRIP_TRAILING_WHITESPACE RESULT_VARIABLE _rc2)
if(NOT _rc2 EQUAL 0 OR NOT EXISTS "${MPICH_INCLUDE}/mpi.h")
  message(FATAL_ERROR "pyrotsph: cannot find mpi.h of the PyPI mpich wheel. Install mpich==5.0.2 from PyPI.")
endif()
message(STATUS "pyrotsph: LAMMPS headers in ${LAMMPS_PY_DIR}/include/lammps, MPI headers in ${MPICH_INCLUDE}")

# Sources grouped like LAMMPS packages: src/ (registration, per-atom state, tensors), src/sph/
# (SPH derivatives, material, fracture, integration), src/gravity/, src/rotation/ (co-rotating
# frame, stabilisation), src/nbody/ (hard-sphere reaccumulation). Headers are included by name.
set(PYROTSPH_PACKAGES sph gravity rotation nbody)
file(GLOB PYROTSPH_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
set(PYROTSPH_INCLUDES ${CMAKE_CURRENT_SOURCE_DIR}/src)
foreach(pkg ${PYROTSPH_PACKAGES})
  file(GLOB _pkg_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/${pkg}/*.cpp)
  list(APPEND PYROTSPH_SOURCES ${_pkg_sources})
  list(APPEND PYROTSPH_INCLUDES ${CMAKE_CURRENT_SOURCE_DIR}/src/${pkg})
endforeach()
add_library(pyrotsphplugin MODULE ${PYROTSPH_SOURCES})
set_target_properties(pyrotsphplugin PROPERTIES PREFIX "" SUFFIX ".so" CXX_STANDARD 17 CXX_STANDARD_REQUIRED ON)
target_include_directories(pyrotsphplugin PRIVATE ${LAMMPS_PY_DIR}/include/lammps ${MPICH_INCLUDE} ${PYROTSPH_INCLUDES})
target_compile_definitions(pyrotsphplugin PRIVATE LAMMPS_SMALLBIG)
# MPI symbols come from the libmpi that liblammps already loaded into the process.
target_compile_options(pyrotsphplugin PRIVATE -O3 -fno-math-errno -Wall -Wno-unused-parameter)
if(NOT CMAKE_CXX_FLAGS MATCHES "-march")
  # Portable default; set CMAKE_CXX_FLAGS=-march=native for a local speed build.
  target_compile_options(pyrotsphplugin PRIVATE -march=x86-64-v2)
endif()

if(SKBUILD)
  install(TARGETS pyrotsphplugin LIBRARY DESTINATION pyrotsph/lib)
else()
  install(TARGETS pyrotsphplugin LIBRARY DESTINATION lib)
endif()
