# dock_client against the installed client library (libfima-client-dev): docs/protocol.md §8.
#   cmake -S . -B build && cmake --build build && build/dock_client 192.168.10.20
cmake_minimum_required(VERSION 3.20)
project(dock_client LANGUAGES CXX)
find_package(FimaClient 0.1 REQUIRED)
add_executable(dock_client dock_client.cpp)
target_link_libraries(dock_client PRIVATE FimaClient::fima_client)
