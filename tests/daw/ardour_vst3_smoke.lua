-- Headless Ardour session for tests/daw/ardour_vst3_smoke.sh (run with ardour7-lua).
-- Environment: SMOKE_SESSION_DIR (new session folder), SMOKE_OUT (result file, key=value
-- lines), SMOKE_SECONDS (transport time to play), SMOKE_MODE (live|anticipation|procedural),
-- SMOKE_NOTES (1 = put the "Skeleton Smoke Notes" Lua note generator before the plugin),
-- SMOKE_BUNDLE_DIR (the plugin must be loaded from below this folder).
io.stdout:setvbuf ("no")

local function env (k, d) local v = os.getenv (k); if v == nil or v == "" then return d end; return v end
local session_dir = assert (os.getenv ("SMOKE_SESSION_DIR"), "SMOKE_SESSION_DIR not set")
local out_path = assert (os.getenv ("SMOKE_OUT"), "SMOKE_OUT not set")
local seconds = tonumber (env ("SMOKE_SECONDS", "10"))
local mode_name = env ("SMOKE_MODE", "live")
local want_notes = env ("SMOKE_NOTES", "1") == "1"
local bundle_dir = env ("SMOKE_BUNDLE_DIR", "")
local modes = { live = 0, anticipation = 1, procedural = 2 }
local mode = assert (modes[mode_name], "SMOKE_MODE must be live, anticipation or procedural")

local out = assert (io.open (out_path, "w"))
local function result (k, v) out:write (k .. "=" .. tostring (v) .. "\n"); out:flush (); print ("smoke: " .. k .. " = " .. tostring (v)) end
local function fail (msg) result ("error", msg); out:close (); error (msg) end

assert (AudioEngine:set_backend ("None (Dummy)", "ardour", ""), "cannot select the Dummy backend")
local s = create_session (session_dir, "smoke", 48000)
if not s then fail ("create_session failed") end
local sr = Session:nominal_sample_rate ()
result ("sample_rate", sr)

-- The plugin must be in Ardour's plugin list (PluginManager, filled from the VST3 cache).
local found = nil
for p in ARDOUR.LuaAPI.list_plugins ():iter () do
	if p.type == ARDOUR.PluginType.VST3 and p.name == "Skeleton Pianist" then found = p end
end
if not found then fail ("Skeleton Pianist (VST3) not in Ardour's plugin list") end
result ("listed", found.name .. " | " .. found.unique_id .. " | " .. found.path)
if bundle_dir ~= "" and string.sub (found.path, 1, #bundle_dir) ~= bundle_dir then
	fail ("plugin listed from " .. found.path .. ", not from " .. bundle_dir)
end

local midi = ARDOUR.DataType ("midi")
local tl = Session:new_midi_track (ARDOUR.ChanCount (midi, 1), ARDOUR.ChanCount (midi, 1), true,
	ARDOUR.PluginInfo (), nil, nil, 1, "Piano", ARDOUR.PresentationInfo.max_order, ARDOUR.TrackMode.Normal, true, false)
if tl:size () ~= 1 then fail ("new_midi_track failed") end
local track = tl:front ()

local proc = ARDOUR.LuaAPI.new_plugin (Session, "Skeleton Pianist", ARDOUR.PluginType.VST3, "")
if proc:isnil () then fail ("LuaAPI.new_plugin (Skeleton Pianist, VST3) returned nil") end
if track:add_processor_by_index (proc, 0, nil, true) ~= 0 then fail ("add_processor_by_index failed") end
local plug = proc:to_insert ():plugin (0)
result ("instantiated", plug:name () .. " type=" .. tostring (plug:get_info ().type) .. " params=" .. plug:parameter_count ())
if plug:get_info ().type ~= ARDOUR.PluginType.VST3 then fail ("instantiated plugin is not a VST3") end

if not ARDOUR.LuaAPI.set_processor_param (proc, 0, mode) then fail ("cannot set Mode") end
local v, _ = ARDOUR.LuaAPI.get_processor_param (proc, 0, true)
result ("mode", mode_name .. " (param 0 = " .. tostring (v) .. ")")

if want_notes then
	local gen = ARDOUR.LuaAPI.new_plugin (Session, "Skeleton Smoke Notes", ARDOUR.PluginType.Lua, "")
	if gen:isnil () then fail ("Lua note generator 'Skeleton Smoke Notes' not found") end
	if track:add_processor_by_index (gen, 0, nil, true) ~= 0 then fail ("cannot add the note generator") end
end
local chain = {}
local i = 0
while true do
	local p = track:nth_processor (i)
	if p:isnil () then break end
	chain[#chain + 1] = p:display_name ()
	i = i + 1
end
result ("chain", table.concat (chain, " > "))
ARDOUR.LuaAPI.usleep (500000)
local okl, lat = pcall (function () return proc:to_insert ():effective_latency () end)
if not okl then okl, lat = pcall (function () return proc:signal_latency () end) end
result ("latency_samples", okl and lat or "?")

local function mono () local okm, m = pcall (function () return ARDOUR.LuaAPI.monotonic_time () end); return okm and m or 0 end
result ("mono_request_roll", mono ())
Session:request_roll (ARDOUR.TransportRequestSource.TRS_UI)
local t0 = nil
local waited = 0
-- Ardour first pre-rolls the worst-case latency, then the playhead moves.
while waited < (seconds + 10) * 10 do
	ARDOUR.LuaAPI.usleep (100000)
	waited = waited + 1
	if Session:transport_rolling () and Session:transport_sample () > 0 then
		if not t0 then t0 = waited; result ("mono_playhead_moving", mono ()); result ("playhead_at_first_poll", Session:transport_sample ()) end
		if (waited - t0) >= seconds * 10 then break end
	end
end
local rolled = Session:transport_sample ()
result ("mono_stop", mono ())
for _, f in ipairs ({ "audible_sample", "worst_latency_preroll", "worst_output_latency", "worst_route_latency", "io_latency" }) do
	local okf, val = pcall (function () return Session[f] (Session) end)
	if okf then result (f, val) end
end
local was_rolling = Session:transport_rolling ()
Session:request_stop (false, false, ARDOUR.TransportRequestSource.TRS_UI)
ARDOUR.LuaAPI.usleep (500000)
result ("rolling_before_stop", was_rolling)
result ("wall_seconds_rolling", t0 and (waited - t0) / 10 or 0)
result ("transport_seconds", string.format ("%.3f", rolled / sr))
result ("stopped", not Session:transport_rolling ())
if not was_rolling then fail ("transport did not roll") end
close_session ()
result ("closed", true)
out:close ()
