# Included by the interface packages' CMakeLists.txt after their find_package() calls.
# The PyPI wheels of ROS 2 Jazzy export their *__rosidl_generator_py targets with the include
# directory of the machine that built them (/opt/python/...). Point those at this interpreter's
# Python and NumPy headers instead; on a regular ROS installation nothing matches and this is a no-op.
find_package(Python3 REQUIRED COMPONENTS Interpreter Development NumPy)
get_directory_property(_imported IMPORTED_TARGETS)
foreach(_target IN LISTS _imported)
  if(_target MATCHES "__rosidl_generator_py$")
    get_target_property(_dirs ${_target} INTERFACE_INCLUDE_DIRECTORIES)
    if(_dirs)
      list(FILTER _dirs EXCLUDE REGEX "^/opt/python/")
      list(APPEND _dirs ${Python3_INCLUDE_DIRS} ${Python3_NumPy_INCLUDE_DIRS})
      set_target_properties(${_target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_dirs}")
    endif()
  endif()
endforeach()
