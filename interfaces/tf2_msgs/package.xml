<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>tf2_msgs</name>
  <version>0.36.4</version>
  <description>
    TFMessage of ROS 2 Jazzy's tf2_msgs (ros2/geometry2, jazzy, 0.36.4), built from its unchanged
    definition: no wheel of tf2_msgs exists. Only TFMessage (/tf and /tf_static) is built.
  </description>
  <maintainer email="maintainers@example.org">table-wiping maintainers</maintainer>
  <license>BSD</license>
  <url type="repository">https://github.com/ros2/geometry2</url>
  <author>Eitan Marder-Eppstein</author>
  <author email="tfoote@osrfoundation.org">Tully Foote</author>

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
