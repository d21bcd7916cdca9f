# coop_dynamics_interfaces: srv/QueryCapacity.srv, id_node's typed capacity query; srv/MinimalDuration.srv, its fastest
# timing; action/MoveObject.action, its move action (~/move).
# Built by colcon beside coop_dynamics (scripts/setup.sh), from a ROS 2 Jazzy install or from the
# ROS wheels of requirements/ros.txt in a venv.
cmake_minimum_required(VERSION 3.21)  # cmake_language(DEFER), the IMPORTED_TARGETS directory property
project(coop_dynamics_interfaces)

find_package(ament_cmake REQUIRED)

# In a venv of the ROS wheels nothing sets AMENT_PREFIX_PATH, where ament looks up the type
# supports (get_used_typesupports): use the prefix ament_cmake was found in (<prefix>/share/ament_cmake/cmake).
if("$ENV{AMENT_PREFIX_PATH}" STREQUAL "")
  cmake_path(GET ament_cmake_DIR PARENT_PATH _coop_prefix)
  cmake_path(GET _coop_prefix PARENT_PATH _coop_prefix)
  cmake_path(GET _coop_prefix PARENT_PATH _coop_prefix)
  set(ENV{AMENT_PREFIX_PATH} "${_coop_prefix}")
  message(STATUS "AMENT_PREFIX_PATH is unset: using ${_coop_prefix}, where ament_cmake is")
endif()

find_package(rosidl_default_generators REQUIRED)
find_package(trajectory_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)

# The message wheels' exported targets (<pkg>__rosidl_generator_py) name the include folders of
# the machine that built them (/opt/python/cp3XX-cp3XX/include/..., its numpy's include): CMake
# refuses to generate with a missing include folder. Once every target is imported (at the end
# of this file), drop the folders that do not exist here; this package's own Python extension
# gets this machine's Python and numpy headers from rosidl_generator_py. A no-op on a ROS install.
function(coop_drop_missing_include_dirs)
  get_property(_targets DIRECTORY "${CMAKE_CURRENT_SOURCE_DIR}" PROPERTY IMPORTED_TARGETS)
  set(_dropped 0)
  foreach(_target IN LISTS _targets)
    get_target_property(_dirs ${_target} INTERFACE_INCLUDE_DIRECTORIES)
    if(NOT _dirs)
      continue()
    endif()
    set(_kept)
    foreach(_dir IN LISTS _dirs)
      if(_dir MATCHES "^\\$<" OR EXISTS "${_dir}")
        list(APPEND _kept "${_dir}")
      else()
        math(EXPR _dropped "${_dropped} + 1")
      endif()
    endforeach()
    set_target_properties(${_target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_kept}")
  endforeach()
  if(_dropped)
    message(STATUS "dropped ${_dropped} missing include folders of imported targets (ROS wheels built elsewhere)")
  endif()
endfunction()
cmake_language(DEFER CALL coop_drop_missing_include_dirs)

rosidl_generate_interfaces(${PROJECT_NAME}
  "srv/QueryCapacity.srv"
  "srv/MinimalDuration.srv"
  "action/MoveObject.action"
  DEPENDENCIES trajectory_msgs geometry_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
