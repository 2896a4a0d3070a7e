"""MCAP bags in rosbag2's layout: write, read, repair (pure core; nodes in *_node modules).

Importing this package never imports rclpy; ``read_messages(decode='ros')`` does, when called.
"""
from uav_bag.errors import (BagError, BagNotFoundError, BagWriteError, CorruptBagError,
                            DefinitionNotFoundError)
from uav_bag.msgdef import default_definitions, MessageDefinitions
from uav_bag.qos_yaml import dump_qos, parse_qos, QosSpec
from uav_bag.reader import (bag_info, BagInfo, BagReader, message_class, RawMessage,
                            read_messages, TopicInfo)
from uav_bag.repair import reindex, repair, RepairReport
from uav_bag.writer import BagWriter, WriterConfig

__all__ = [
    'BagError', 'BagInfo', 'BagNotFoundError', 'BagReader', 'BagWriteError', 'BagWriter',
    'CorruptBagError', 'DefinitionNotFoundError', 'MessageDefinitions', 'QosSpec', 'RawMessage',
    'RepairReport', 'TopicInfo', 'WriterConfig', 'bag_info', 'default_definitions', 'dump_qos',
    'message_class', 'parse_qos', 'read_messages', 'reindex', 'repair',
]
