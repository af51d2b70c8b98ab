# tf2_msgs/msg/TFMessage, the one message of ROS 2's tf2_msgs that omnirt publishes (package.xml says why).
cmake_minimum_required(VERSION 3.16)
project(tf2_msgs)
find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(geometry_msgs REQUIRED)
# The PyPI wheels' exported Python targets name their build machine's include paths
# (/opt/python/...): point them at this interpreter's.
find_package(Python3 REQUIRED COMPONENTS Interpreter Development.Module NumPy)
foreach(dep builtin_interfaces std_msgs geometry_msgs)
  if(TARGET ${dep}::${dep}__rosidl_generator_py)
    set_target_properties(${dep}::${dep}__rosidl_generator_py PROPERTIES
      INTERFACE_INCLUDE_DIRECTORIES "${Python3_INCLUDE_DIRS};${Python3_NumPy_INCLUDE_DIRS}")
  endif()
endforeach()
rosidl_generate_interfaces(${PROJECT_NAME} "msg/TFMessage.msg" DEPENDENCIES geometry_msgs)
ament_package()
