# The ROS 2 Jazzy wheels' exported `*__rosidl_generator_py` (and similar) targets name the
# Python and NumPy include directories of the machine that built the wheels, which do not
# exist here, and CMake refuses a target whose include directory is missing. At the end of
# this directory's configuration (cmake_language DEFER: after every find_package), every
# imported target loses the include directories that do not exist and gains this machine's
# Python and NumPy ones. A no-op on a ROS 2 installed from binaries, whose paths exist.
execute_process(
  COMMAND "${Python3_EXECUTABLE}" -c
    "import sysconfig, numpy; print(sysconfig.get_paths()['include']); print(numpy.get_include())"
  OUTPUT_VARIABLE _sem_python_includes
  OUTPUT_STRIP_TRAILING_WHITESPACE
  RESULT_VARIABLE _sem_python_result)
if(NOT _sem_python_result EQUAL 0)
  message(FATAL_ERROR "${Python3_EXECUTABLE} cannot tell its include directories "
                      "(is NumPy installed in it?)")
endif()
string(REPLACE "\n" ";" _sem_python_includes "${_sem_python_includes}")

function(_sem_mend_imported_includes)
  get_property(_targets DIRECTORY "${CMAKE_CURRENT_SOURCE_DIR}" PROPERTY IMPORTED_TARGETS)
  foreach(_target IN LISTS _targets)
    get_target_property(_dirs ${_target} INTERFACE_INCLUDE_DIRECTORIES)
    if(NOT _dirs)
      continue()
    endif()
    set(_kept "")
    set(_missing FALSE)
    foreach(_dir IN LISTS _dirs)
      if(_dir MATCHES "^\\$<" OR EXISTS "${_dir}")
        list(APPEND _kept "${_dir}")
      else()
        set(_missing TRUE)
      endif()
    endforeach()
    if(_missing)
      list(APPEND _kept ${_sem_python_includes})
      set_target_properties(${_target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_kept}")
    endif()
  endforeach()
endfunction()

cmake_language(DEFER DIRECTORY "${CMAKE_CURRENT_SOURCE_DIR}" CALL _sem_mend_imported_includes)
