# C++ closed loop of a P-CMP skill: the AOTInductor package of the safe fused step (pcmp_torch.fast)
# against MuJoCo's C API. Built by `python -m pcmp_torch deploy` with nothing downloaded:
#   Torch_DIR   = <site-packages>/torch/share/cmake/Torch   (libtorch of the installed torch wheel)
#   MUJOCO_ROOT = <site-packages>/mujoco                    (libmujoco.so.* and include/ of the mujoco wheel)
cmake_minimum_required(VERSION 3.18)
project(pcmp_deploy LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

find_package(Torch REQUIRED)
set(MUJOCO_ROOT "" CACHE PATH "the installed mujoco wheel's package directory")
file(GLOB MUJOCO_LIB "${MUJOCO_ROOT}/libmujoco.so*")
if(NOT MUJOCO_LIB OR NOT EXISTS "${MUJOCO_ROOT}/include/mujoco/mujoco.h")
  message(FATAL_ERROR "MUJOCO_ROOT=${MUJOCO_ROOT} holds no libmujoco.so* and include/mujoco/mujoco.h")
endif()
list(GET MUJOCO_LIB 0 MUJOCO_LIB)

add_executable(pcmp_deploy pcmp_deploy.cpp)
target_include_directories(pcmp_deploy PRIVATE "${MUJOCO_ROOT}/include")
target_link_libraries(pcmp_deploy PRIVATE ${TORCH_LIBRARIES} "${MUJOCO_LIB}")
# find libtorch and libmujoco where they are installed, without LD_LIBRARY_PATH
get_filename_component(TORCH_LIB_DIR "${TORCH_LIBRARY}" DIRECTORY)
set_target_properties(pcmp_deploy PROPERTIES BUILD_RPATH "${TORCH_LIB_DIR};${MUJOCO_ROOT}")
