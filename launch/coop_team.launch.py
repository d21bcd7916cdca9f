"""The arm team on a ROS 2 install: recorder, reference, id_node and the simulated plant.

    ros2 launch coop_dynamics coop_team.launch.py [config:=/path/system.yaml] [distribution:=optimal]
        [record:=false] [output:=recordings/run_x] [duration:=2.0] [namespace:=/team1]

The same start as ``coop_team`` (coop_dynamics/nodes/team_launcher.py, for installs without
ros2 launch): the plant runs in lockstep and publishes state 0 only once id_node and the recorder
listen (wait_for_subscribers), so nothing is missed; Ctrl-C stops every node. With a real robot
instead of the plant, leave plant_node out (plant:=false) and remap id_node's topics to the
drivers' (see README "ROS interface").
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PythonExpression
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare
from launch.substitutions import PathJoinSubstitution


def generate_launch_description() -> LaunchDescription:
    share = FindPackageShare('coop_dynamics')
    config = LaunchConfiguration('config')
    namespace = LaunchConfiguration('namespace')
    record = LaunchConfiguration('record')
    common = {'config': config}
    return LaunchDescription([
        DeclareLaunchArgument('config', default_value=PathJoinSubstitution([share, 'config', 'paper.yaml']),
                              description='system YAML'),
        DeclareLaunchArgument('distribution', default_value='zero_internal', description="id_node's distribution"),
        DeclareLaunchArgument('record', default_value='true', description='run the recorder'),
        DeclareLaunchArgument('plant', default_value='true', description='run the simulated plant'),
        DeclareLaunchArgument('output', default_value='', description="bag folder ('' = recordings/run_<stamp>)"),
        DeclareLaunchArgument('duration', default_value='0.0', description='sim s after which the plant stops'),
        DeclareLaunchArgument('namespace', default_value='', description='namespace of every node'),
        Node(package='coop_dynamics', executable='recorder_node', namespace=namespace, condition=IfCondition(record),
             parameters=[common, {'output': LaunchConfiguration('output')}], output='screen'),
        Node(package='coop_dynamics', executable='reference_node', namespace=namespace, parameters=[common],
             output='screen'),
        Node(package='coop_dynamics', executable='id_node', namespace=namespace, output='screen',
             parameters=[PathJoinSubstitution([share, 'config', 'id_node.yaml']), common,
                         {'distribution': LaunchConfiguration('distribution')}]),
        Node(package='coop_dynamics', executable='plant_node', namespace=namespace, output='screen',
             condition=IfCondition(LaunchConfiguration('plant')),
             parameters=[common, {'lockstep': True, 'duration': LaunchConfiguration('duration'),
                                  'wait_for_subscribers': PythonExpression(["2 if '", record, "' == 'true' else 1"])}]),
    ])
