cmake_minimum_required(VERSION 3.8)
project(bee_interfaces)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/Flower.msg"
  "msg/Scenario.msg"
  "msg/AgentHello.msg"
  "msg/BeeObservation.msg"
  "msg/BeeBrief.msg"
  "msg/BeeAction.msg"
  "msg/FailureEvent.msg"
  "msg/OrphanList.msg"
  "msg/OrphanClaim.msg"
  "msg/ClaimWindow.msg"
  "msg/OrphanAssignment.msg"
  "msg/EpisodeSummary.msg"
  "msg/StepRecord.msg"
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
