# The ROS 2 Jazzy PyPI wheels were built in a manylinux container, and the
# CMake export files they ship name that container's Python include directory
# (/opt/python/cp311-cp311/include/python3.11 and the numpy headers under its
# site-packages) in INTERFACE_INCLUDE_DIRECTORIES of every
# <pkg>__rosidl_generator_py target. That directory does not exist on
# the machine that builds this package, and CMake's generate step rejects it.
#
# te_planner_relocate_python_include() rewrites, on every imported target seen
# in this directory, each include directory that does not exist: one ending in
# include/python3.X becomes the include directory of the Python we build for,
# one ending in numpy/_core/include (or numpy/core/include) that of its numpy.
# Any other missing directory stops the configure step with its name, so no
# error is ever passed over as harmless. A regular ROS install (apt, source)
# names existing paths, so nothing changes there.
function(te_planner_relocate_python_include)
  find_package(Python3 REQUIRED COMPONENTS Interpreter Development NumPy)
  get_property(targets DIRECTORY PROPERTY IMPORTED_TARGETS)
  foreach(target IN LISTS targets)
    get_target_property(dirs ${target} INTERFACE_INCLUDE_DIRECTORIES)
    if(NOT dirs)
      continue()
    endif()
    set(new_dirs "")
    set(changed FALSE)
    foreach(dir IN LISTS dirs)
      if(EXISTS "${dir}" OR dir MATCHES "^\\$<")
        list(APPEND new_dirs "${dir}")
      elseif(dir MATCHES "/include/python3\\.[0-9]+$")
        list(APPEND new_dirs ${Python3_INCLUDE_DIRS})
        set(changed TRUE)
      elseif(dir MATCHES "/numpy/(_core|core)/include$")
        list(APPEND new_dirs ${Python3_NumPy_INCLUDE_DIRS})
        set(changed TRUE)
      else()
        message(FATAL_ERROR "${target} names the missing include directory ${dir}")
      endif()
    endforeach()
    if(changed)
      list(REMOVE_DUPLICATES new_dirs)
      set_target_properties(${target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${new_dirs}")
      message(STATUS "te_planner_interfaces: relocated Python include of ${target}")
    endif()
  endforeach()
endfunction()
