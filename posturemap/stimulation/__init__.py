"""Stimulation: the channel table (recruitment, limits), the stimulator's safety layer, adapters from
controller outputs to pulse widths, frame sinks (CSV, JSON lines, UDP) and log replay.
May import the layers below it: infra, config, model, posture, muscles.
"""
from .adapters import ActivationAdapter, pulse_widths_from_normalised, table_for_subject
from .channels import Channel, ChannelError, ChannelTable, channel_table
from .sinks import (CSV_FIXED_COLUMNS, LOG_SCHEMA, LOG_SCHEMA_VERSION, UDP_MAGIC, UDP_VERSION, CsvSink, FrameFormatError,
                    JsonlSink, Sink, UdpReceiver, UdpSink, decode_udp, encode_udp)
from .stimulator import (DEFAULT_FRAME_PERIOD_S, DEFAULT_MAX_FRAME_GAP_S, DEFAULT_RATE_LIMIT_US,
                         DEFAULT_RATE_LIMIT_US_PER_S, DEFAULT_WATCHDOG_S, Flag, Frame, Mailbox, Stimulator, flag_names,
                         run_loop)

__all__ = ["ActivationAdapter", "CSV_FIXED_COLUMNS", "Channel", "ChannelError", "ChannelTable", "CsvSink",
           "DEFAULT_FRAME_PERIOD_S", "DEFAULT_MAX_FRAME_GAP_S", "DEFAULT_RATE_LIMIT_US", "DEFAULT_RATE_LIMIT_US_PER_S",
           "DEFAULT_WATCHDOG_S", "Flag", "Frame", "FrameFormatError", "JsonlSink",
           "LOG_SCHEMA", "LOG_SCHEMA_VERSION", "Mailbox", "Sink", "Stimulator", "UDP_MAGIC", "UDP_VERSION",
           "UdpReceiver", "UdpSink", "channel_table", "decode_udp", "encode_udp", "flag_names",
           "pulse_widths_from_normalised", "run_loop", "table_for_subject"]
