--[[
  synthair_airspeed.lua -- hand synthair-companion's synthetic airspeed to ArduPilot's
  scripting airspeed backend (ARSPD_TYPE=20 or ARSPD2_TYPE=20).

  The companion (component 191, the vehicle's system id) sends NAMED_VALUE_FLOAT at
  10 Hz:
    SYN_ASPD   synthetic airspeed [m/s], NaN while its estimate is not valid
    SYN_ASIG   1-sigma of SYN_ASPD [m/s]
    PITOT_FLT  1.0 while its monitor reports the pitot failed, 0.0 otherwise
  This script receives them with mavlink:init / mavlink:register_rx_msgid /
  mavlink:receive_chan and calls handle_script_airspeed() on the airspeed backend
  airspeed:get_backend(SYNA_INST), once per fresh SYN_ASPD.

  SYNA_MODE selects how:
    0  off
    1  replacement (default): feed only while PITOT_FLT = 1 is fresh, i.e. while the
       companion reports the pitot failed. The rest of the time the backend gets no
       data, stays unhealthy, and ArduPilot keeps using the pitot (ARSPD_PRIMARY).
    2  always: feed continuously, a second airspeed sensor.
  In replacement mode the script also makes the synthetic sensor the primary one while
  it feeds it (SYNA_SWITCH=1, default): ArduPilot keeps ARSPD_PRIMARY while that sensor
  is healthy, and a blocked or leaking pitot still delivers data, so without the switch
  the autopilot would go on flying on the bad pitot. ARSPD_PRIMARY is set with
  param:set (not saved) and restored as soon as the feeding stops.
  Data older than SYNA_STALE_MS (500 ms, the backend's own timeout) is never fed, so
  when the companion stops the backend turns unhealthy within 500 ms
  (AP_AIRSPEED_SCRIPTING_TIMEOUT_MS). Only messages from component SYNA_COMPID (191;
  0 = any) of our own system id are used. SYNA_MAX_SIG > 0 also refuses a SYN_ASPD
  whose SYN_ASIG is larger (or missing).

  The constants below are the parameter defaults; the SYNA_* parameters (created by
  this script, table key PARAM_TABLE_KEY) override them at run time. See
  tools/ardupilot/README.md for installation.
--]]

local MODE_DEFAULT = 1         -- 0 off, 1 replacement while PITOT_FLT=1, 2 always
local INSTANCE_DEFAULT = 1     -- backend index: 0 = ARSPD_TYPE, 1 = ARSPD2_TYPE
local COMPID_DEFAULT = 191     -- MAV_COMP_ID_ONBOARD_COMPUTER; 0 accepts any component
local STALE_MS_DEFAULT = 500   -- same as AP_AIRSPEED_SCRIPTING_TIMEOUT_MS
local MAX_SIGMA_DEFAULT = 0    -- [m/s]; 0 disables the sigma check
local SWITCH_DEFAULT = 1       -- replacement mode: make ours ARSPD_PRIMARY while fed

local PARAM_TABLE_KEY = 139    -- must differ from other scripts' table keys
local PARAM_PREFIX = "SYNA_"
local UPDATE_MS = 50           -- 20 Hz: a 10 Hz SYN_ASPD is fed within 50 ms
local MAX_MSGS_PER_UPDATE = 40 -- bound the work of one run
local MSGID_NAMED_VALUE_FLOAT = 251
local VERSION = "1.0"

local MAV_SEVERITY = {EMERGENCY=0, ALERT=1, CRITICAL=2, ERROR=3, WARNING=4, NOTICE=5,
                      INFO=6, DEBUG=7}

-- parameters ------------------------------------------------------------------------

local params_ok = param:add_table(PARAM_TABLE_KEY, PARAM_PREFIX, 8)

local function bind_add_param(name, idx, default)
  if not params_ok then
    return nil
  end
  if not param:add_param(PARAM_TABLE_KEY, idx, name, default) then
    return nil
  end
  local p = Parameter()
  if not p:init(PARAM_PREFIX .. name) then
    return nil
  end
  return p
end

--[[
  // @Param: SYNA_MODE
  // @DisplayName: SynthAir airspeed feed mode
  // @Values: 0:Off,1:Replacement while the companion reports the pitot failed,2:Always
  // @User: Standard
--]]
local SYNA_MODE = bind_add_param("MODE", 1, MODE_DEFAULT)
--[[
  // @Param: SYNA_INST
  // @DisplayName: Airspeed backend index fed (0 = ARSPD_TYPE, 1 = ARSPD2_TYPE)
  // @Range: 0 1
--]]
local SYNA_INST = bind_add_param("INST", 2, INSTANCE_DEFAULT)
--[[
  // @Param: SYNA_COMPID
  // @DisplayName: MAVLink component id of the companion (0 = any)
  // @Range: 0 255
--]]
local SYNA_COMPID = bind_add_param("COMPID", 3, COMPID_DEFAULT)
--[[
  // @Param: SYNA_STALE_MS
  // @DisplayName: Age above which companion data is not used
  // @Units: ms
  // @Range: 100 2000
--]]
local SYNA_STALE_MS = bind_add_param("STALE_MS", 4, STALE_MS_DEFAULT)
--[[
  // @Param: SYNA_MAX_SIG
  // @DisplayName: Largest SYN_ASIG accepted (0 = no check)
  // @Units: m/s
--]]
local SYNA_MAX_SIG = bind_add_param("MAX_SIG", 5, MAX_SIGMA_DEFAULT)
--[[
  // @Param: SYNA_SWITCH
  // @DisplayName: Replacement mode: set ARSPD_PRIMARY to the synthetic sensor while fed
  // @Values: 0:No,1:Yes
--]]
local SYNA_SWITCH = bind_add_param("SWITCH", 6, SWITCH_DEFAULT)

local function get(p, default)
  if p then
    local v = p:get()
    if v ~= nil then
      return v
    end
  end
  return default
end

local sysid_param = Parameter()
if not sysid_param:init("SYSID_THISMAV") then
  sysid_param = nil
end

-- MAVLink -----------------------------------------------------------------------------

mavlink:init(1, 20)
mavlink:register_rx_msgid(MSGID_NAMED_VALUE_FLOAT)

local function to_ms(v)
  if v == nil then
    return nil
  end
  if type(v) == "number" then
    return v
  end
  return v:toint()  -- uint32_t_ud
end

--[[
  receive_chan() hands over the C structure mavlink_message_t as a string (not the
  wire frame): checksum u16, magic, len, incompat_flags, compat_flags, seq, then
  sysid/compid/msgid and the payload (zero-filled by the parser after a truncated
  MAVLink2 payload). Firmware with 32-bit system ids uses a 299-byte structure
  (sysid u32 at 8, compid at 12, msgid at 13, payload at 16); older firmware 291 bytes
  (sysid at 8, compid at 9, msgid at 10, payload at 13), 1-based offsets.
  NAMED_VALUE_FLOAT payload: time_boot_ms u32, value float, name char[10].
--]]
local function decode_named_value_float(msg)
  local sysid, compid, msgid, ofs
  if #msg >= 299 then
    sysid, compid, msgid = string.unpack("<I4BI3", msg, 8)
    ofs = 16
  elseif #msg >= 30 then
    sysid, compid, msgid = string.unpack("<BBI3", msg, 8)
    ofs = 13
  else
    return nil
  end
  if msgid ~= MSGID_NAMED_VALUE_FLOAT or #msg < ofs + 17 then
    return nil
  end
  local _, value, name = string.unpack("<I4fc10", msg, ofs)
  name = string.match(name, "^[^\0]*")
  return sysid, compid, name, value
end

-- state -------------------------------------------------------------------------------

local aspd, aspd_ms, aspd_new = nil, nil, false
local asig, asig_ms = nil, nil
local fault, fault_ms = false, nil
local backend, backend_inst = nil, nil
local feeding = false
local saved_primary = nil  -- ARSPD_PRIMARY before we switched it
local last_backend_warn_ms = nil
local ignored = 0

local function handle(msg, rx_ms)
  local sysid, compid, name, value = decode_named_value_float(msg)
  if not sysid then
    return
  end
  local want_comp = math.floor(get(SYNA_COMPID, COMPID_DEFAULT))
  if want_comp ~= 0 and compid ~= want_comp then
    ignored = ignored + 1
    return
  end
  if sysid_param then
    local own = sysid_param:get()
    if own and sysid ~= math.floor(own) then
      ignored = ignored + 1
      return
    end
  end
  if name == "SYN_ASPD" then
    aspd, aspd_ms, aspd_new = value, rx_ms, true
  elseif name == "SYN_ASIG" then
    asig, asig_ms = value, rx_ms
  elseif name == "PITOT_FLT" then
    fault, fault_ms = value >= 0.5, rx_ms
  end
end

local function fresh(t_ms, now, stale)
  return t_ms ~= nil and now - t_ms <= stale and now - t_ms >= -stale
end

local function restore_primary()
  if saved_primary ~= nil then
    param:set("ARSPD_PRIMARY", saved_primary)
    gcs:send_text(MAV_SEVERITY.NOTICE,
                  string.format("SynthAir: ARSPD_PRIMARY back to %d", math.floor(saved_primary)))
    saved_primary = nil
  end
end

local function switch_primary(inst)
  if saved_primary ~= nil or math.floor(get(SYNA_SWITCH, SWITCH_DEFAULT)) ~= 1 then
    return
  end
  local current = param:get("ARSPD_PRIMARY")
  if current == nil or math.floor(current) == inst then
    return
  end
  if param:set("ARSPD_PRIMARY", inst) then
    saved_primary = current
    gcs:send_text(MAV_SEVERITY.WARNING,
                  string.format("SynthAir: ARSPD_PRIMARY %d -> %d (synthetic)",
                                math.floor(current), inst))
  end
end

local function set_feeding(on, why)
  if on == feeding then
    return
  end
  feeding = on
  if on then
    gcs:send_text(MAV_SEVERITY.WARNING,
                  string.format("SynthAir: feeding synthetic airspeed to ARSPD%d (%s)",
                                backend_inst + 1, why))
  else
    gcs:send_text(MAV_SEVERITY.NOTICE, "SynthAir: stopped feeding airspeed (" .. why .. ")")
    restore_primary()
  end
end

local function get_backend(now)
  local inst = math.floor(get(SYNA_INST, INSTANCE_DEFAULT))
  if backend == nil or backend_inst ~= inst then
    backend = airspeed:get_backend(inst)
    backend_inst = inst
    local quiet = last_backend_warn_ms ~= nil and now - last_backend_warn_ms <= 10000
    if backend == nil and not quiet then
      last_backend_warn_ms = now
      gcs:send_text(MAV_SEVERITY.WARNING,
                    string.format("SynthAir: no airspeed backend %d; set ARSPD%s_TYPE=20",
                                  inst, inst == 0 and "" or tostring(inst + 1)))
    end
  end
  return backend
end

local function feed(now)
  local mode = math.floor(get(SYNA_MODE, MODE_DEFAULT))
  local stale = get(SYNA_STALE_MS, STALE_MS_DEFAULT)
  if mode ~= 1 and mode ~= 2 then
    aspd_new = false
    set_feeding(false, "SYNA_MODE off")
    return
  end
  if mode == 1 and not (fault and fresh(fault_ms, now, stale)) then
    aspd_new = false
    set_feeding(false, fault_ms and fresh(fault_ms, now, stale) and "pitot OK"
                or "no fault flag from companion")
    return
  end
  if not aspd_new then
    if feeding and not fresh(aspd_ms, now, stale) then
      set_feeding(false, "companion data stale")
    end
    return
  end
  aspd_new = false
  if not fresh(aspd_ms, now, stale) then
    return
  end
  local v = aspd
  if v == nil or v ~= v or v < 0 or v > 300 then  -- NaN: estimate not valid
    if feeding then
      set_feeding(false, "synthetic estimate not valid")
    end
    return
  end
  local max_sig = get(SYNA_MAX_SIG, MAX_SIGMA_DEFAULT)
  local sig_ok = asig ~= nil and asig == asig and asig <= max_sig and fresh(asig_ms, now, stale)
  if max_sig > 0 and not sig_ok then
    if feeding then
      set_feeding(false, "synthetic sigma too large")
    end
    return
  end
  local be = get_backend(now)
  if be == nil then
    return
  end
  be:handle_script_airspeed(v)
  set_feeding(true, mode == 1 and "pitot failed" or "always")
  if mode == 1 then
    switch_primary(backend_inst)
  elseif saved_primary ~= nil then
    restore_primary()  -- SYNA_MODE changed to 2 while switched
  end
end

local function update()
  local now = to_ms(millis())
  for _ = 1, MAX_MSGS_PER_UPDATE do
    local msg, _, rx = mavlink:receive_chan()
    if not msg then
      break
    end
    handle(msg, to_ms(rx) or now)
  end
  feed(now)
end

local function protected_wrapper()
  local ok, err = pcall(update)
  if not ok then
    gcs:send_text(MAV_SEVERITY.ERROR, "SynthAir: internal error: " .. tostring(err))
    return protected_wrapper, 1000
  end
  return protected_wrapper, UPDATE_MS
end

gcs:send_text(MAV_SEVERITY.INFO,
              string.format("SynthAir airspeed %s: mode %d, ARSPD%d%s", VERSION,
                            math.floor(get(SYNA_MODE, MODE_DEFAULT)),
                            math.floor(get(SYNA_INST, INSTANCE_DEFAULT)) + 1,
                            params_ok and "" or " (no SYNA_ params: constants)"))

return protected_wrapper, UPDATE_MS
