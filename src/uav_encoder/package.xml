<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>uav_encoder</name>
  <version>0.1.0</version>
  <description>Convolutional autoencoder that compresses the two 64x64 camera images to 2x2 codes: model, data generation, training, encoder node.</description>
  <maintainer email="maintainers@users.noreply.uavrl.example">Uavrl maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>uav_common</exec_depend>
  <exec_depend>uav_bag</exec_depend>
  <exec_depend>uav_msgs</exec_depend>
  <exec_depend>python3-torch</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-opencv</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>uav_sim</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
