--[[
  Stubs of the ArduPilot scripting bindings that synthair_airspeed.lua uses, written
  after libraries/AP_Scripting/docs/docs.lua and the C++ behind them:

    millis()                        -> uint32_t_ud (has :toint())
    gcs:send_text(severity, text)
    param:add_table(key, prefix, n) / param:add_param(key, idx, name, default) / param:get(name)
    Parameter() / Parameter(name), :init(name), :get()
    airspeed:get_backend(instance)  -> backend or nil
    backend:handle_script_airspeed(m/s) / :handle_script_temperature(degC) /
      :handle_script_differential_pressure(Pa)
    mavlink:init(num_rx_msgid, queue_len) / :register_rx_msgid(id) /
      :receive_chan() -> (mavlink_message_t as a string, chan, uint32_t_ud rx time ms)

  stub.push_frame(wire_bytes, rx_ms, chan) turns a *wire* frame into the C structure
  mavlink_message_t as ArduPilot's parser leaves it (payload zero-filled to its full
  length, as mavlink_frame_char_buffer does), in the 291-byte layout (8-bit sysid) or,
  with stub.layout = 299, the MAVLink 2.1 layout (32-bit sysid, target fields at the
  end), and queues it for receive_chan() only if its id was registered.
--]]

stub = {
  now_ms = 0,
  layout = 291,
  params = {},          -- name -> value (presets win over add_param defaults)
  presets = {},
  backend_from_ms = 0,  -- get_backend() returns nil before this time
  backend_instances = {[0] = false, [1] = true},
  calls = {},           -- {t, method, value, instance}
  texts = {},           -- {t, severity, text}
  queue = {},
  queue_len = 0,
  registered = {},
  dropped = 0,
  init_calls = 0,
}

local function u32(v)
  return setmetatable({v = v}, {__index = {toint = function(self) return self.v end}})
end

function millis()
  return u32(stub.now_ms)
end

gcs = {}
function gcs:send_text(severity, text)
  assert(type(severity) == "number" and severity >= 0 and severity <= 7, "bad severity")
  assert(type(text) == "string", "text must be a string")
  table.insert(stub.texts, {stub.now_ms, severity, text})
  io.write(string.format("TEXT %d %d %s\n", stub.now_ms, severity, text))
end

local tables = {}
param = {}
function param:add_table(key, prefix, n)
  assert(key >= 0 and key <= 200 and n >= 1 and n <= 63, "bad add_table arguments")
  if tables[key] and tables[key].prefix ~= prefix then
    return false
  end
  tables[key] = {prefix = prefix, n = n}
  return true
end
function param:add_param(key, idx, name, default)
  local t = tables[key]
  if not t or idx < 1 or idx > t.n then
    return false
  end
  local full = t.prefix .. name
  assert(#full <= 16, "parameter name too long: " .. full)
  if stub.presets[full] ~= nil then
    stub.params[full] = stub.presets[full]
  else
    stub.params[full] = default
  end
  return true
end
function param:get(name)
  return stub.params[name]
end
function param:set(name, value)
  if stub.params[name] == nil then
    return false
  end
  stub.params[name] = value
  io.write(string.format("PARAM %d %s %s\n", stub.now_ms, name, tostring(value)))
  return true
end

function Parameter(name)
  local obj = {name = name}
  function obj:init(n)
    if stub.params[n] == nil then
      return false
    end
    self.name = n
    return true
  end
  function obj:get()
    return stub.params[self.name]
  end
  if name ~= nil and stub.params[name] == nil then
    error("Parameter: no such parameter " .. name)
  end
  return obj
end

local function make_backend(instance)
  local be = {instance = instance}
  local function rec(method)
    return function(self, value)
      assert(self == be, method .. " must be called with ':'")
      assert(type(value) == "number", method .. " takes a number")
      table.insert(stub.calls, {stub.now_ms, method, value, instance})
      io.write(string.format("CALL %d %s %.6f %d\n", stub.now_ms, method, value, instance))
      return true
    end
  end
  be.handle_script_airspeed = rec("handle_script_airspeed")
  be.handle_script_temperature = rec("handle_script_temperature")
  be.handle_script_differential_pressure = rec("handle_script_differential_pressure")
  return be
end

local backends = {}
airspeed = {}
function airspeed:get_backend(instance)
  assert(self == airspeed, "get_backend must be called with ':'")
  if stub.now_ms < stub.backend_from_ms or not stub.backend_instances[instance] then
    return nil
  end
  backends[instance] = backends[instance] or make_backend(instance)
  return backends[instance]
end

mavlink = {}
function mavlink:init(num_rx_msgid, queue_len)
  assert(self == mavlink, "mavlink:init must be called with ':'")
  stub.init_calls = stub.init_calls + 1
  stub.queue_len = queue_len
  stub.max_ids = num_rx_msgid
end
function mavlink:register_rx_msgid(id)
  assert(self == mavlink, "register_rx_msgid must be called with ':'")
  assert(stub.queue_len > 0, "register_rx_msgid before mavlink:init")
  local n = 0
  for _ in pairs(stub.registered) do n = n + 1 end
  if stub.registered[id] or n >= stub.max_ids then
    return false
  end
  stub.registered[id] = true
  return true
end
function mavlink:receive_chan()
  assert(self == mavlink, "receive_chan must be called with ':'")
  local item = table.remove(stub.queue, 1)
  if not item then
    return nil
  end
  return item.msg, item.chan, u32(item.rx_ms)
end

-- wire frame -> mavlink_message_t string
function stub.to_struct(frame)
  local magic = string.byte(frame, 1)
  local len, incompat, compat, seq, sysid, compid, msgid, payload_at
  if magic == 0xFD then
    len, incompat, compat, seq, sysid, compid, msgid = string.unpack("<BBBBBBI3", frame, 2)
    payload_at = 11
  elseif magic == 0xFE then
    len, seq, sysid, compid, msgid = string.unpack("<BBBBB", frame, 2)
    incompat, compat = 0, 0
    payload_at = 7
  else
    error("not a MAVLink frame")
  end
  local payload = string.sub(frame, payload_at, payload_at + len - 1)
  local checksum = string.unpack("<H", frame, payload_at + len)
  local sig = string.sub(frame, payload_at + len + 2)
  payload = payload .. string.rep("\0", 264 - #payload)  -- zero-filled payload64[33]
  local ck = string.pack("<H", checksum)
  sig = sig .. string.rep("\0", 13 - #sig)
  if stub.layout == 299 then
    return string.pack("<HBBBBBI4BI3", checksum, magic, len, incompat, compat, seq, sysid,
                       compid, msgid) .. payload .. ck .. sig .. string.pack("<I4B", 0, 0),
           msgid
  end
  return string.pack("<HBBBBBBBI3", checksum, magic, len, incompat, compat, seq, sysid,
                     compid, msgid) .. payload .. ck .. sig, msgid
end

function stub.push_frame(frame, rx_ms, chan)
  local msg, msgid = stub.to_struct(frame)
  stub.push_struct(msg, msgid, rx_ms, chan)
end

function stub.push_struct(msg, msgid, rx_ms, chan)
  if msgid ~= nil and not stub.registered[msgid] then
    stub.dropped = stub.dropped + 1
    return
  end
  if #stub.queue >= stub.queue_len then
    stub.dropped = stub.dropped + 1  -- ArduPilot drops when the script's queue is full
    return
  end
  table.insert(stub.queue, {msg = msg, chan = chan or 0, rx_ms = rx_ms or stub.now_ms})
end

return stub
