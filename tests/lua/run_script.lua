--[[
  Runs an ArduPilot Lua script against the stubs the way AP_Scripting does: the chunk
  is run once, then the function it returns is called again after the delay it
  returns, on a simulated millisecond clock. The bindings are checked against
  api_signatures.txt (next to the stubs) unless the scenario says "no_signatures".

  lua run_script.lua STUBS.lua SCRIPT.lua SCENARIO

  SCENARIO lines (times in ms, in any order):
    param NAME VALUE          preset one of the SCRIPT's parameters (wins over its default)
    apparam NAME VALUE|none   an ArduPilot parameter (none: the firmware has no such
                              parameter). Preset: ARSPD_PRIMARY 0, ARSPD_USE 1,
                              ARSPD2_USE 0 (the recommended configuration)
    sysid_param NAME|none     which system-id parameter the firmware has: MAV_SYSID
                              (4.7+, default), SYSID_THISMAV (older), none
    sysid N                   its value (default 1)
    setparam T NAME VALUE     ArduPilot sets a parameter at T (e.g. its health check
                              clearing ARSPD2_USE)
    eas2tas K|nil|nan         ahrs:get_EAS2TAS() (default 1.0)
    layout 291|299            mavlink_message_t layout handed to the script
    backend_from T            airspeed:get_backend() returns nil before T
    backends I...             instances with ARSPDn_TYPE=20 (default: 1)
    no_backend                airspeed:get_backend() always returns nil
    no_signatures             do not wrap the bindings with api_signatures.txt checks
    frame T HEX [RX_T]        a wire frame arriving at T (receive timestamp RX_T, default T)
    struct T HEX              a raw mavlink_message_t string (malformed on purpose)
    run T                     simulate until T
  Output: the stubs' CALL/TEXT/PARAM/APSET lines, then
  "END <t> <calls> <texts> <dropped: queue full> <not registered>".
--]]

local stubs_path, script_path, scenario_path = arg[1], arg[2], arg[3]
local stub = dofile(stubs_path)

local function unhex(h)
  return (h:gsub("%x%x", function(c) return string.char(tonumber(c, 16)) end))
end

local function value(tok)
  if tok == "none" or tok == "nil" then
    return nil
  elseif tok == "nan" then
    return 0 / 0
  end
  return assert(tonumber(tok), "not a number: " .. tostring(tok))
end

local events, run_until = {}, 0
local ap_params = {ARSPD_PRIMARY = 0, ARSPD_USE = 1, ARSPD2_USE = 0}
local sysid_name, sysid = "MAV_SYSID", 1
local signatures = true
for line in io.lines(scenario_path) do
  local w = {}
  for tok in line:gmatch("%S+") do w[#w + 1] = tok end
  local cmd = w[1]
  if cmd == nil or cmd:sub(1, 1) == "#" then
    -- comment
  elseif cmd == "param" then
    stub.presets[w[2]] = value(w[3])
  elseif cmd == "apparam" then
    ap_params[w[2]] = value(w[3])
  elseif cmd == "sysid_param" then
    sysid_name = w[2] ~= "none" and w[2] or nil
  elseif cmd == "sysid" then
    sysid = value(w[2])
  elseif cmd == "setparam" then
    events[#events + 1] = {t = tonumber(w[2]), kind = cmd, name = w[3], value = value(w[4]),
                           seq = #events}
  elseif cmd == "eas2tas" then
    stub.eas2tas = value(w[2])
  elseif cmd == "layout" then
    stub.layout = tonumber(w[2])
  elseif cmd == "backend_from" then
    stub.backend_from_ms = tonumber(w[2])
  elseif cmd == "backends" then
    stub.backend_instances = {}
    for k = 2, #w do stub.backend_instances[tonumber(w[k])] = true end
  elseif cmd == "no_backend" then
    stub.backend_instances = {}
  elseif cmd == "no_signatures" then
    signatures = false
  elseif cmd == "frame" or cmd == "struct" then
    events[#events + 1] = {t = tonumber(w[2]), kind = cmd, data = unhex(w[3]),
                           rx = tonumber(w[4] or w[2]), seq = #events}
  elseif cmd == "run" then
    run_until = math.max(run_until, tonumber(w[2]))
  else
    error("bad scenario line: " .. line)
  end
end
for name, v in pairs(ap_params) do
  stub.params[name] = v
end
if sysid_name then
  stub.params[sysid_name] = sysid
end
table.sort(events, function(a, b)
  if a.t == b.t then return a.seq < b.seq end
  return a.t < b.t
end)
if signatures then
  stub.load_signatures(stubs_path:gsub("[^/]*$", "") .. "api_signatures.txt")
end

local chunk = assert(loadfile(script_path))
local fn, delay = chunk()
assert(type(fn) == "function", "the script must return a function")
local next_call = stub.now_ms + (delay or 0)
local ev = 1

while stub.now_ms <= run_until do
  while ev <= #events and events[ev].t <= stub.now_ms do
    local e = events[ev]
    if e.kind == "frame" then
      stub.push_frame(e.data, e.rx)
    elseif e.kind == "struct" then
      stub.push_struct(e.data, nil, e.rx)
    else
      stub.ardupilot_set(e.name, e.value)
    end
    ev = ev + 1
  end
  if fn and stub.now_ms >= next_call then
    fn, delay = fn()
    if fn == nil then
      io.write(string.format("EXIT %d\n", stub.now_ms))
      break
    end
    assert(type(delay) == "number" and delay > 0, "the script must return a delay")
    next_call = stub.now_ms + delay
  end
  stub.now_ms = stub.now_ms + 1
end
io.write(string.format("END %d %d %d %d %d\n", stub.now_ms, #stub.calls, #stub.texts,
                       stub.dropped, stub.unregistered))
