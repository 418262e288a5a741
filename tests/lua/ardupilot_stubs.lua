--[[
  Stubs of the ArduPilot scripting bindings that synthair_airspeed.lua uses, written
  after libraries/AP_Scripting/docs/docs.lua and the C++ behind them
  (libraries/AP_Scripting/lua_bindings.cpp, AP_Airspeed_Scripting.cpp):

    millis()                        -> uint32_t_ud (has :toint())
    gcs:send_text(severity, text)   text at most 50 characters (STATUSTEXT.text char[50])
    param:add_table(key, prefix, n) / param:add_param(key, idx, name, default) /
      param:get(name) -> number|nil / param:set(name, value) -> false if unknown
    Parameter() / Parameter(name), :init(name), :get()
    airspeed:get_backend(instance)  -> backend or nil
    backend:handle_script_airspeed(m/s EAS) / :handle_script_temperature(degC) /
      :handle_script_differential_pressure(Pa)
    ahrs:get_EAS2TAS()              -> stub.eas2tas (default 1.0)
    mavlink:init(queue_len, num_rx_msgid) / :register_rx_msgid(id) /
      :receive_chan() -> (mavlink_message_t as a string, chan, uint32_t_ud rx time ms)

  mavlink:init follows lua_mavlink_init() in lua_bindings.cpp: the FIRST argument is
  the receive queue depth (get_uint32(L, 2, 0, 25)), the SECOND the number of message
  ids (get_uint32(L, 3, 0, 25)). docs.lua names them the other way round
  (mavlink:init(num_rx_msgid, msg_queue_length)); the C code is what runs. Only the
  first call allocates (data.rx_buffer == nullptr), as in ArduPilot. A message arriving
  while the queue holds queue_len messages is dropped (ObjectBuffer::push fails);
  register_rx_msgid beyond num_rx_msgid ids raises "no registrations free".

  stub.load_signatures(path) reads tests/lua/api_signatures.txt and wraps every binding
  listed there with a check of its argument count and types; a binding the stubs
  provide but the table does not list raises an error when called.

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
  eas2tas = 1.0,        -- ahrs:get_EAS2TAS() (may be nil or NaN on purpose)
  calls = {},           -- {t, method, value, instance}
  texts = {},           -- {t, severity, text}
  queue = {},
  queue_len = nil,      -- nil until mavlink:init
  max_ids = 0,
  registered = {},
  dropped = 0,          -- registered messages lost because the queue was full
  unregistered = 0,     -- messages never queued: id not registered
  init_calls = 0,
}

local TEXT_MAX = 50

-- a misuse of a binding: reported on stdout (the script's pcall would hide the message,
-- or cut it to 50 characters) and raised as a Lua error, as the C binding would
local function fail(msg, level)
  io.write(string.format("STUBERROR %d %s\n", stub.now_ms, msg))
  error(msg, (level or 1) + 1)
end
local function check(cond, msg)
  if not cond then
    fail(msg, 3)
  end
end

local U32 = {}
U32.__index = {toint = function(self) return self.v end}
U32.__name = "uint32_t_ud"
local function u32(v)
  return setmetatable({v = v}, U32)
end
stub.u32 = u32

-- get_uint32(L, arg, min, max): an integer (or uint32_t_ud) in min..max, else a Lua error
local function get_uint32(v, lo, hi, what)
  if getmetatable(v) == U32 then
    v = v.v
  end
  local i = type(v) == "number" and math.tointeger(v) or nil
  if i == nil then
    fail(what .. ": integer expected, got " .. tostring(v), 3)
  end
  if i < lo or i > hi then
    fail(what .. ": out of range " .. lo .. ".." .. hi .. ": " .. tostring(i), 3)
  end
  return i
end

function millis()
  return u32(stub.now_ms)
end

gcs = {}
function gcs:send_text(severity, text)
  check(self == gcs, "gcs:send_text must be called with ':'")
  check(type(severity) == "number" and severity >= 0 and severity <= 7, "bad severity")
  check(type(text) == "string", "text must be a string")
  check(#text <= TEXT_MAX, string.format("STATUSTEXT longer than %d characters (%d): %s",
                                          TEXT_MAX, #text, text))
  table.insert(stub.texts, {stub.now_ms, severity, text})
  io.write(string.format("TEXT %d %d %s\n", stub.now_ms, severity, text))
end

local tables = {}
param = {}
function param:add_table(key, prefix, n)
  check(self == param, "param:add_table must be called with ':'")
  check(key >= 0 and key <= 200 and n >= 1 and n <= 63, "bad add_table arguments")
  if tables[key] and tables[key].prefix ~= prefix then
    return false
  end
  tables[key] = {prefix = prefix, n = n}
  return true
end
function param:add_param(key, idx, name, default)
  check(self == param, "param:add_param must be called with ':'")
  local t = tables[key]
  if not t or idx < 1 or idx > t.n then
    return false
  end
  local full = t.prefix .. name
  check(#full <= 16, "parameter name too long: " .. full)
  if stub.presets[full] ~= nil then
    stub.params[full] = stub.presets[full]
  else
    stub.params[full] = default
  end
  return true
end
function param:get(name)
  check(self == param, "param:get must be called with ':'")
  return stub.params[name]
end
function param:set(name, value)
  check(self == param, "param:set must be called with ':'")
  if stub.params[name] == nil then
    return false
  end
  stub.params[name] = value
  io.write(string.format("PARAM %d %s %s\n", stub.now_ms, name, tostring(value)))
  return true
end

-- a scenario's "setparam": ArduPilot itself (e.g. its airspeed health check) sets it
function stub.ardupilot_set(name, value)
  stub.params[name] = value
  io.write(string.format("APSET %d %s %s\n", stub.now_ms, name, tostring(value)))
end

local typed  -- forward: wraps a userdata-like object's methods (load_signatures)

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
    if self.name == nil then
      return nil
    end
    return stub.params[self.name]
  end
  if name ~= nil and stub.params[name] == nil then
    fail("Parameter: no such parameter " .. name, 2)
  end
  return typed(obj, "Parameter_ud")
end

local function make_backend(instance)
  local be = {instance = instance}
  local function rec(method)
    return function(self, value)
      check(self == be, method .. " must be called with ':'")
      check(type(value) == "number", method .. " takes a number")
      table.insert(stub.calls, {stub.now_ms, method, value, instance})
      io.write(string.format("CALL %d %s %.6f %d\n", stub.now_ms, method, value, instance))
      return true
    end
  end
  be.handle_script_airspeed = rec("handle_script_airspeed")
  be.handle_script_temperature = rec("handle_script_temperature")
  be.handle_script_differential_pressure = rec("handle_script_differential_pressure")
  return typed(be, "AP_Airspeed_Backend_ud")
end

local backends = {}
airspeed = {}
function airspeed:get_backend(instance)
  check(self == airspeed, "get_backend must be called with ':'")
  if stub.now_ms < stub.backend_from_ms or not stub.backend_instances[instance] then
    return nil
  end
  backends[instance] = backends[instance] or make_backend(instance)
  return backends[instance]
end

ahrs = {}
function ahrs:get_EAS2TAS()
  check(self == ahrs, "ahrs:get_EAS2TAS must be called with ':'")
  return stub.eas2tas
end

mavlink = {}
function mavlink:init(queue_len, num_rx_msgid)
  check(self == mavlink, "mavlink:init must be called with ':'")
  local q = get_uint32(queue_len, 0, 25, "mavlink:init queue length (argument 1)")
  local n = get_uint32(num_rx_msgid, 0, 25, "mavlink:init number of msg ids (argument 2)")
  stub.init_calls = stub.init_calls + 1
  if stub.queue_len == nil then  -- lua_mavlink_init allocates once
    stub.queue_len = q
    stub.max_ids = n
  end
end
function mavlink:register_rx_msgid(id)
  check(self == mavlink, "register_rx_msgid must be called with ':'")
  get_uint32(id, 0, (1 << 24) - 1, "register_rx_msgid msg id")
  local n = 0
  for _ in pairs(stub.registered) do n = n + 1 end
  if stub.registered[id] then
    return false
  end
  if n >= stub.max_ids then
    fail("no registrations free", 2)
  end
  stub.registered[id] = true
  return true
end
function mavlink:receive_chan()
  check(self == mavlink, "receive_chan must be called with ':'")
  if stub.queue_len == nil then
    fail("RX not initialized", 2)
  end
  local item = table.remove(stub.queue, 1)
  if not item then
    return nil
  end
  return item.msg, item.chan, u32(item.rx_ms)
end

-- api_signatures.txt ------------------------------------------------------------------

local sigs = nil  -- binding -> {min, max, types = {...}}

local function type_ok(v, spec)
  for t in spec:gmatch("[^|]+") do
    if t == "number" and type(v) == "number" then return true end
    if t == "integer" and type(v) == "number" and math.tointeger(v) then return true end
    if t == "string" and type(v) == "string" then return true end
    if t == "boolean" and type(v) == "boolean" then return true end
    if t == "uint32_t_ud" and getmetatable(v) == U32 then return true end
    if t == "nil" and v == nil then return true end
  end
  return false
end

local function check_args(binding, ...)
  local sig = sigs[binding]
  local n = select("#", ...)
  check(n >= sig.min and n <= sig.max, string.format(
    "%s takes %d..%d arguments, called with %d", binding, sig.min, sig.max, n))
  for k = 1, n do
    local v = select(k, ...)
    check(type_ok(v, sig.types[k]), string.format(
      "%s argument %d: %s expected, got %s", binding, k, sig.types[k], tostring(v)))
  end
end

local function unlisted(binding)
  return function()
    fail(binding .. " is not in api_signatures.txt", 2)
  end
end

-- obj:method(...) bindings: self must be the object (':' call), then the listed arguments
local function method(binding, fn, is_self)
  if not sigs[binding] then
    return unlisted(binding)
  end
  return function(self, ...)
    check(is_self(self), binding .. " must be called with ':'")
    check_args(binding, ...)
    return fn(self, ...)
  end
end

typed = function(obj, class)
  if sigs == nil then
    return obj
  end
  for k, v in pairs(obj) do
    if type(v) == "function" then
      obj[k] = method(class .. ":" .. k, v, function(s) return s == obj end)
    end
  end
  return obj
end

function stub.parse_signatures(path)
  local out = {}
  for line in io.lines(path) do
    if line:match("%S") and not line:match("^%s*#") then
      local binding, params = line:match("^%s*(%S+)%s*;%s*([^;]*);")
      assert(binding, "bad api_signatures.txt line: " .. line)
      local sig = {min = 0, max = 0, types = {}}
      for p in params:gmatch("[^,]+") do
        local pname, opt, ptype = p:match("^%s*([%w_]+)(%??):([%w_|]+)%s*$")
        check(pname, "bad parameter '" .. p .. "' in: " .. line)
        sig.max = sig.max + 1
        sig.types[sig.max] = ptype
        if opt == "" then
          check(sig.min == sig.max - 1, "optional parameters must come last: " .. line)
          sig.min = sig.max
        end
      end
      out[binding] = sig
    end
  end
  return out
end

function stub.load_signatures(path)
  sigs = stub.parse_signatures(path)
  for _, g in ipairs({"millis", "Parameter"}) do
    local f = _G[g]
    if sigs[g] then
      _G[g] = function(...)
        check_args(g, ...)
        return f(...)
      end
    else
      _G[g] = unlisted(g)
    end
  end
  for _, name in ipairs({"gcs", "param", "airspeed", "ahrs", "mavlink"}) do
    local obj = _G[name]
    for k, v in pairs(obj) do
      obj[k] = method(name .. ":" .. k, v, function(s) return s == obj end)
    end
  end
  -- uint32_t_ud's methods live in its metatable
  local m = U32.__index
  for k, v in pairs(m) do
    m[k] = method("uint32_t_ud:" .. k, v, function(s) return getmetatable(s) == U32 end)
  end
end

-- wire frame -> mavlink_message_t string ----------------------------------------------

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

-- AP_Scripting::handle_message: only registered ids, and only while the queue has room
function stub.push_struct(msg, msgid, rx_ms, chan)
  if msgid ~= nil and not stub.registered[msgid] then
    stub.unregistered = stub.unregistered + 1
    return
  end
  if stub.queue_len == nil or #stub.queue >= stub.queue_len then
    stub.dropped = stub.dropped + 1  -- ObjectBuffer::push fails: the message is lost
    return
  end
  table.insert(stub.queue, {msg = msg, chan = chan or 0, rx_ms = rx_ms or stub.now_ms})
end

return stub
