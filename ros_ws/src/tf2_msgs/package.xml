<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>tf2_msgs</name>
  <version>0.36.4</version>
  <description>
    The upstream tf2_msgs 0.36.4 (ROS 2 Jazzy) interface definitions, built from source
    because no wheel carries them. The .msg/.srv/.action files are the upstream ones, unchanged.
  </description>
  <maintainer email="workcell@example.org">workcell maintainers</maintainer>
  <license>BSD</license>
  <author>Eitan Marder-Eppstein (upstream definitions)</author>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>

  <depend>builtin_interfaces</depend>
  <depend>geometry_msgs</depend>

  <exec_depend>rosidl_default_runtime</exec_depend>

  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
