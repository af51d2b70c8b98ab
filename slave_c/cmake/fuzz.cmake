# libFuzzer harness of the om_msg codecs and the om_wheel intake (cmake -DOM_FUZZ=ON, clang).
# The zw receive-path harness lives in zw.cmake; tests/soak/fuzz-soak runs both.
if(OM_FUZZ)
  set(_fzm -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all -g -O1)
  add_executable(fuzz_om_msg
    ${CMAKE_CURRENT_SOURCE_DIR}/fuzz/fuzz_om_msg.c
    ${CMAKE_CURRENT_SOURCE_DIR}/src/om_msg.c
    ${CMAKE_CURRENT_SOURCE_DIR}/src/om_msg_desc.c
    ${CMAKE_CURRENT_SOURCE_DIR}/src/om_pid.c
    ${CMAKE_CURRENT_SOURCE_DIR}/src/om_enc.c
    ${CMAKE_CURRENT_SOURCE_DIR}/src/om_cfg.c
    ${CMAKE_CURRENT_SOURCE_DIR}/src/om_wheel.c)
  target_include_directories(fuzz_om_msg PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/include)
  target_compile_options(fuzz_om_msg PRIVATE ${OM_WARNINGS} ${_fzm})
  target_link_options(fuzz_om_msg PRIVATE ${_fzm})
  target_link_libraries(fuzz_om_msg PRIVATE m)
endif()
