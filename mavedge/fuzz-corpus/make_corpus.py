#!/usr/bin/env python3
"""Writes the hand-made part of the corpus: .venv/bin/python make_corpus.py mavedge/fuzz-corpus"""
import os, sys, hashlib, struct
os.environ["MAVLINK20"]="1"
from pymavlink.dialects.v20 import ardupilotmega as m2
from pymavlink.dialects.v10 import ardupilotmega as m1
out=sys.argv[1]
class F: 
    def __init__(s): s.buf=b""
    def write(s,b): s.buf+=b
def mav(v=2, key=None, sysid=255):
    f=F(); mod = m2 if v==2 else m1
    m=mod.MAVLink(f, srcSystem=sysid, srcComponent=190)
    if key: 
        m.signing.secret_key=key; m.signing.sign_outgoing=True; m.signing.link_id=1; m.signing.timestamp=1
    return m
def pk(msg, v=2, key=None, sysid=255):
    mm=mav(v,key,sysid); return bytes(msg.pack(mm))
W={}
hb2=pk(m2.MAVLink_heartbeat_message(6,8,0,0,0,3))
man=pk(m2.MAVLink_manual_control_message(1,500,0,500,0,0))
W["empty"]=b""
W["stx_only_v2"]=b"\xfd"
W["partial_header"]=b"\xfd\xff\x00"
W["len255_truncated"]=b"\xfd\xff\x00\x00\x00\xff\xbe\x00\x00\x00"+bytes(40)
b=bytearray(man); b[2]|=1; W["signed_flag_without_signature"]=bytes(b)
b=bytearray(man); b[2]|=2; W["sysid32_flag"]=bytes(b)
b=bytearray(man); b[2]|=0x80; W["undefined_incompat_flag"]=bytes(b)
W["v1_heartbeat"]=pk(m1.MAVLink_heartbeat_message(6,8,0,0,0,3),v=1)
W["v1_truncated"]=W["v1_heartbeat"][:-3]
b=bytearray(hb2); b[7]=0x99; b[8]=0x99; W["unknown_msgid"]=bytes(b)
b=bytearray(man); b[-1]^=0xff; W["bad_crc"]=bytes(b)
W["signed_wrong_key"]=pk(m2.MAVLink_command_long_message(1,1,400,0,1,21196,0,0,0,0,0),key=hashlib.sha256(b"guess").digest())
W["two_frames_junk_between"]=b"\x00\x13"+man+b"\xaa"*7+hb2
W["many_stx"]=b"\xfd"*2000+man
W["oversize"]=(man*400)[:9000]
W["mission_count_65535"]=pk(m2.MAVLink_mission_count_message(1,1,65535,0))
W["command_long_nan_interval"]=pk(m2.MAVLink_command_long_message(1,1,511,0,32,float('nan'),0,0,0,0,0))
W["command_long_inf_arm"]=pk(m2.MAVLink_command_long_message(1,1,400,0,float('inf'),float('-inf'),0,0,0,0,0))
W["request_data_stream_all_65535hz"]=pk(m2.MAVLink_request_data_stream_message(1,1,0,65535,1))
W["param_set_nan"]=pk(m2.MAVLink_param_set_message(1,1,b"FS_PILOT_TIMEOUT",float('nan'),9))
W["param_request_read_index_max"]=pk(m2.MAVLink_param_request_read_message(1,1,b"",32767))
W["setup_signing_for_other_vehicle"]=pk(m2.MAVLink_setup_signing_message(9,1,[7]*32,5))
W["mission_item_int_out_of_upload"]=pk(m2.MAVLink_mission_item_int_message(1,1,3,3,16,0,1,0,0,0,0,0,0,0))
W["manual_control_from_sysid0"]=pk(m2.MAVLink_manual_control_message(1,32767,-32768,-32768,32767,65535),sysid=0)
os.makedirs(out, exist_ok=True)
for k,v in W.items():
    open(os.path.join(out,k+".bin"),"wb").write(v)
print(len(W))
