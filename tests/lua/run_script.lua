--[[
  Runs an ArduPilot Lua script against the stubs the way AP_Scripting does: the chunk
  is run once, then the function it returns is called again after the delay it
  returns, on a simulated millisecond clock.

  lua run_script.lua STUBS.lua SCRIPT.lua SCENARIO

  SCENARIO lines (times in ms, in any order):
    param NAME VALUE          preset a parameter (wins over the script's default)
    layout 291|299            mavlink_message_t layout handed to the script
    backend_from T            airspeed:get_backend() returns nil before T
    no_backend                airspeed:get_backend() always returns nil
    sysid N                   SYSID_THISMAV (default 1)
    frame T HEX [RX_T]        a wire frame arriving at T (receive timestamp RX_T, default T)
    struct T HEX              a raw mavlink_message_t string (malformed on purpose)
    run T                     simulate until T
  Output: the stubs' CALL/TEXT/PARAM lines, then "END <t> <calls> <texts> <dropped>".
--]]

local stubs_path, script_path, scenario_path = arg[1], arg[2], arg[3]
local stub = dofile(stubs_path)

local function unhex(h)
  return (h:gsub("%x%x", function(c) return string.char(tonumber(c, 16)) end))
end

local events, run_until = {}, 0
stub.params["SYSID_THISMAV"] = 1
stub.params["ARSPD_PRIMARY"] = 0
for line in io.lines(scenario_path) do
  local w = {}
  for tok in line:gmatch("%S+") do w[#w + 1] = tok end
  local cmd = w[1]
  if cmd == nil or cmd:sub(1, 1) == "#" then
    -- comment
  elseif cmd == "param" then
    stub.presets[w[2]] = tonumber(w[3])
  elseif cmd == "layout" then
    stub.layout = tonumber(w[2])
  elseif cmd == "backend_from" then
    stub.backend_from_ms = tonumber(w[2])
  elseif cmd == "no_backend" then
    stub.backend_instances = {}
  elseif cmd == "sysid" then
    stub.params["SYSID_THISMAV"] = tonumber(w[2])
  elseif cmd == "frame" or cmd == "struct" then
    events[#events + 1] = {t = tonumber(w[2]), kind = cmd, data = unhex(w[3]),
                           rx = tonumber(w[4] or w[2]), seq = #events}
  elseif cmd == "run" then
    run_until = math.max(run_until, tonumber(w[2]))
  else
    error("bad scenario line: " .. line)
  end
end
table.sort(events, function(a, b)
  if a.t == b.t then return a.seq < b.seq end
  return a.t < b.t
end)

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
    else
      stub.push_struct(e.data, nil, e.rx)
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
io.write(string.format("END %d %d %d %d\n", stub.now_ms, #stub.calls, #stub.texts, stub.dropped))
