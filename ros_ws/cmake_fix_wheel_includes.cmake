# Work around a bug of the ros-jazzy-* wheels: imported targets of the message
# packages carry an include directory from the machine that built the wheels
# (/opt/python/cp3XX-cp3XX/include/python3.XX). CMake's generate step fails on a
# path that does not exist, so drop such paths from every imported target.
function(workcell_fix_wheel_include_dirs)
  get_property(_targets DIRECTORY PROPERTY IMPORTED_TARGETS)
  foreach(_t IN LISTS _targets)
    get_target_property(_dirs ${_t} INTERFACE_INCLUDE_DIRECTORIES)
    if(_dirs)
      set(_kept "")
      foreach(_d IN LISTS _dirs)
        if(NOT _d MATCHES "^/opt/python/" AND (EXISTS "${_d}" OR _d MATCHES "\\$<"))
          list(APPEND _kept "${_d}")
        endif()
      endforeach()
      set_target_properties(${_t} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_kept}")
    endif()
  endforeach()
endfunction()
