--[[
  synthair_airspeed.lua -- hand synthair-companion's synthetic airspeed to ArduPilot's
  scripting airspeed backend (ARSPDn_TYPE=20, ArduPilot 4.8 and later: PR #33812).

  The companion (component 191, the vehicle's system id) sends NAMED_VALUE_FLOAT at
  10 Hz:
    SYN_ASPD   synthetic TRUE airspeed [m/s], NaN while its estimate is not valid
    SYN_ASIG   1-sigma of SYN_ASPD [m/s]
    PITOT_FLT  1.0 while its monitor reports the pitot failed, 0.0 otherwise
  This script receives them (mavlink:init / register_rx_msgid / receive_chan) and calls
  handle_script_airspeed() on airspeed:get_backend(SYNA_INST) once per fresh SYN_ASPD,
  converted to the EQUIVALENT airspeed the backend takes (TAS / ahrs:get_EAS2TAS()).

  SYNA_MODE selects how:
    0  off
    1  replacement (default): feed only while PITOT_FLT = 1 is fresh. While feeding,
       the synthetic sensor is switched in: ARSPDn_USE = 1 and ARSPD_PRIMARY = SYNA_INST
       (param:set, never saved), both put back when the feeding stops. ArduPilot keeps
       ARSPD_PRIMARY while that sensor is healthy, so the pitot's health-check
       re-enable cycle cannot put the vehicle back on a blocked pitot. Configure the
       synthetic sensor with ARSPDn_USE = 0: it then needs no pre-flight calibration
       and ArduPilot's health check leaves it alone until it is switched in.
    2  always: feed continuously, a second airspeed sensor; parameters untouched.
  Data older than SYNA_STALE_MS (500 ms, the backend's own timeout) is never fed, so
  when the companion stops the backend turns unhealthy within 500 ms. Only messages
  from component SYNA_COMPID (191; 0 = any) of our own system id (MAV_SYSID, or
  SYSID_THISMAV on older firmware) are used. SYNA_MAX_SIG > 0 also refuses a SYN_ASPD
  whose SYN_ASIG is larger (or missing). Every STATUSTEXT fits one 50-character
  message. See tools/ardupilot/README.md.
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
-- mavlink:init(queue_length, num_rx_msgid): lua_mavlink_init() reads the receive queue
-- depth first (at most 25). The companion sends 4 NAMED_VALUE_FLOAT every 100 ms and
-- the script reads every 50 ms: 20 leaves room for a late run of the script.
local RX_QUEUE_LENGTH = 20
local NUM_RX_MSGID = 1
local MAX_MSGS_PER_UPDATE = 40 -- bound the work of one run
local MSGID_NAMED_VALUE_FLOAT = 251
local TEXT_MAX = 50            -- STATUSTEXT.text is char[50]
local VERSION = "1.1"

local MAV_SEVERITY = {EMERGENCY=0, ALERT=1, CRITICAL=2, ERROR=3, WARNING=4, NOTICE=5,
                      INFO=6, DEBUG=7}

local function say(severity, fmt, ...)
  gcs:send_text(severity, string.sub(string.format(fmt, ...), 1, TEXT_MAX))
end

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
  // @DisplayName: Replacement mode: switch the synthetic sensor in while fed
  // @Description: 1: set ARSPDn_USE=1 and ARSPD_PRIMARY to it while fed, restore after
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

-- the vehicle's system id: MAV_SYSID since 4.7, SYSID_THISMAV before
local sysid_param = nil
for _, name in ipairs({"MAV_SYSID", "SYSID_THISMAV"}) do
  local p = Parameter()
  if p:init(name) then
    sysid_param = p
    break
  end
end

-- the backend's ARSPDn_USE: ARSPD_USE for instance 0, ARSPD2_USE for 1
local function use_param_name(inst)
  return inst == 0 and "ARSPD_USE" or string.format("ARSPD%d_USE", inst + 1)
end

-- MAVLink -----------------------------------------------------------------------------

mavlink:init(RX_QUEUE_LENGTH, NUM_RX_MSGID)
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
local saved_primary = nil  -- ARSPD_PRIMARY before we switched it in
local saved_use = nil      -- ARSPDn_USE of our instance before we switched it in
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

-- replacement: switch the synthetic sensor in / out -----------------------------------

local switched = nil        -- replacement: the instance switched in, nil while none

local function switch_out()
  if switched == nil then
    return
  end
  local inst = switched
  switched = nil
  local primary = param:get("ARSPD_PRIMARY")
  if saved_primary ~= nil and primary ~= nil and primary ~= saved_primary then
    param:set("ARSPD_PRIMARY", saved_primary)
    say(MAV_SEVERITY.NOTICE, "SynthAir: ARSPD_PRIMARY back to %d", math.floor(saved_primary))
  end
  local use_name = use_param_name(inst)
  local use = param:get(use_name)
  if saved_use ~= nil and use ~= nil and use ~= saved_use then
    param:set(use_name, saved_use)
  end
  saved_primary, saved_use = nil, nil
end

-- Called on every feed. ArduPilot's health check judges every sensor by the primary's
-- airspeed (AP_Airspeed_Health.cpp) and sets ARSPDn_USE = 0 on all of them when it
-- disagrees with the wind estimate, so a USE cleared while we feed is set again.
local function switch_in(inst)
  if math.floor(get(SYNA_SWITCH, SWITCH_DEFAULT)) ~= 1 then
    return
  end
  local use_name = use_param_name(inst)
  local use = param:get(use_name)
  if switched == nil then
    switched = inst
    saved_use = use
    saved_primary = param:get("ARSPD_PRIMARY")
    if use ~= nil and math.floor(use) == 0 then
      param:set(use_name, 1)
    end
    if saved_primary ~= nil and math.floor(saved_primary) ~= inst then
      param:set("ARSPD_PRIMARY", inst)
      say(MAV_SEVERITY.WARNING, "SynthAir: ARSPD_PRIMARY %d -> %d (synthetic)",
          math.floor(saved_primary), inst)
    end
  elseif use ~= nil and math.floor(use) == 0 and param:set(use_name, 1) then
    say(MAV_SEVERITY.WARNING, "SynthAir: %s was cleared, set 1", use_name)
  end
end

local function set_feeding(on, why)
  if on == feeding then
    return
  end
  feeding = on
  if on then
    say(MAV_SEVERITY.WARNING, "SynthAir: feeding ARSPD%d (%s)", backend_inst + 1, why)
  else
    say(MAV_SEVERITY.NOTICE, "SynthAir: stopped feeding (%s)", why)
    switch_out()
  end
end

local function get_backend(now)
  local inst = math.floor(get(SYNA_INST, INSTANCE_DEFAULT))
  if backend == nil or backend_inst ~= inst then
    if backend_inst ~= inst then  -- SYNA_INST changed: give the old sensor back first
      set_feeding(false, "SYNA_INST changed")
    end
    backend = airspeed:get_backend(inst)
    backend_inst = inst
    local quiet = last_backend_warn_ms ~= nil and now - last_backend_warn_ms <= 10000
    if backend == nil and not quiet then
      last_backend_warn_ms = now
      say(MAV_SEVERITY.WARNING, "SynthAir: no backend %d; set ARSPD%s_TYPE=20",
          inst, inst == 0 and "" or tostring(inst + 1))
    end
  end
  return backend
end

-- TAS -> EAS with ArduPilot's own factor, which it multiplies back for the TAS it uses
local function equivalent(v_tas)
  local k = ahrs:get_EAS2TAS()
  if k == nil or k ~= k or k < 0.5 or k > 3 then
    return v_tas
  end
  return v_tas / k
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
                or "no fault flag")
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
      set_feeding(false, "estimate not valid")
    end
    return
  end
  local max_sig = get(SYNA_MAX_SIG, MAX_SIGMA_DEFAULT)
  local sig_ok = asig ~= nil and asig == asig and asig <= max_sig and fresh(asig_ms, now, stale)
  if max_sig > 0 and not sig_ok then
    if feeding then
      set_feeding(false, "sigma too large")
    end
    return
  end
  local be = get_backend(now)
  if be == nil then
    return
  end
  be:handle_script_airspeed(equivalent(v))
  set_feeding(true, mode == 1 and "pitot failed" or "always")
  if mode == 1 then
    switch_in(backend_inst)
  else
    switch_out()  -- SYNA_MODE changed to 2 while switched in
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
    say(MAV_SEVERITY.ERROR, "SynthAir: error: %s", tostring(err))
    return protected_wrapper, 1000
  end
  return protected_wrapper, UPDATE_MS
end

say(MAV_SEVERITY.INFO, "SynthAir airspeed %s: mode %d, ARSPD%d%s", VERSION,
    math.floor(get(SYNA_MODE, MODE_DEFAULT)), math.floor(get(SYNA_INST, INSTANCE_DEFAULT)) + 1,
    params_ok and "" or " (no params)")

return protected_wrapper, UPDATE_MS
