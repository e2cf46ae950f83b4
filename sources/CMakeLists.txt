# The binary of one staged C FMU tree (build/<Fmu>/fmi<N>/, written by shovelsim.build), for this platform.
# shovelsim.build configures it once per FMU and FMI version and passes:
#   FMU_NAME       model identifier (the library's name)
#   FMU_TREE       the staged tree: sources/ holds fmi/, lib/, model/
#   FMU_SOURCES    the C files, relative to FMU_TREE/sources (the model description's list)
#   FMU_PLATFORM   binaries/ folder name (fmpy's: linux64 or x86_64-linux, darwin64, win64, ...)
#   FMU_SUFFIX     shared library suffix (.so, .dylib, .dll)
#   FMI_HEADERS    the FMI headers (fmpy's c-code folder)
#   FMU_OPTIONS    the FMU's own compiler options (interface.toml compiler_options; GCC/Clang syntax)
#   FMU_EXTRA      further flags (sanitizers, debug info), GCC/Clang syntax
cmake_minimum_required(VERSION 3.16)
project(shovelsim_fmu LANGUAGES C)

foreach(required FMU_NAME FMU_TREE FMU_SOURCES FMU_PLATFORM FMU_SUFFIX FMI_HEADERS)
    if(NOT DEFINED ${required})
        message(FATAL_ERROR "${required} is not set: configure through shovelsim.build")
    endif()
endforeach()

set(sources)
foreach(file IN LISTS FMU_SOURCES)
    list(APPEND sources "${FMU_TREE}/sources/${file}")
endforeach()

add_library(fmu SHARED ${sources})
target_include_directories(fmu PRIVATE "${FMU_TREE}/sources" "${FMI_HEADERS}")
set(out "${FMU_TREE}/binaries/${FMU_PLATFORM}")
set_target_properties(fmu PROPERTIES
    OUTPUT_NAME "${FMU_NAME}" PREFIX "" SUFFIX "${FMU_SUFFIX}"
    C_STANDARD 99 C_STANDARD_REQUIRED ON C_EXTENSIONS OFF
    C_VISIBILITY_PRESET hidden POSITION_INDEPENDENT_CODE ON
    LIBRARY_OUTPUT_DIRECTORY "${out}" RUNTIME_OUTPUT_DIRECTORY "${out}")
foreach(config IN LISTS CMAKE_CONFIGURATION_TYPES)  # multi-config generators (Visual Studio, Xcode)
    string(TOUPPER "${config}" config)
    set_target_properties(fmu PROPERTIES LIBRARY_OUTPUT_DIRECTORY_${config} "${out}"
                                         RUNTIME_OUTPUT_DIRECTORY_${config} "${out}")
endforeach()

if(MSVC)
    target_compile_options(fmu PRIVATE /O2 /W4)
else()
    separate_arguments(options UNIX_COMMAND "${FMU_OPTIONS}")
    separate_arguments(extra UNIX_COMMAND "${FMU_EXTRA}")
    # -O3 first: the FMU's own options and the extra flags come after it and win. -O3 without fast-math keeps every
    # IEEE operation (the FMUs' outputs are bitwise -O2's) in fewer instructions: it vectorises the estimator's lanes
    # (lib/lanes.h); -fno-math-errno lets sqrt vectorise and inline (nothing here reads errno).
    target_compile_options(fmu PRIVATE -O3 -fno-math-errno -Wall -Wextra -Werror ${options} ${extra})
    target_link_options(fmu PRIVATE ${extra})
    target_link_libraries(fmu PRIVATE m)
    if(CMAKE_SYSTEM_NAME STREQUAL "Linux" AND CMAKE_SYSTEM_PROCESSOR MATCHES "x86_64|AMD64")
        # glibc 2.17's symbol versions (fmi/glibc_compat.h): the FMU loads on old distributions too
        target_compile_options(fmu PRIVATE -include "${FMU_TREE}/sources/fmi/glibc_compat.h")
    endif()
    if(UNIX AND NOT APPLE)  # ELF linkers
        # Export the FMI functions alone: hidden visibility does not reach the load-time resolvers GCC writes for
        # the estimator's AVX2 clones (lib/lanes.h), so the linker keeps every other symbol local.
        target_link_options(fmu PRIVATE "-Wl,--version-script=${CMAKE_CURRENT_SOURCE_DIR}/fmi/exports.map")
    endif()
endif()
