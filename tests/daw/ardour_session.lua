-- Headless Ardour 7 session for the DAW smoke test (tests/tests/daw_ardour.rs), run with
-- ardour7-lua on the Dummy audio backend. Two phases, one ardour7-lua process each:
--
--   SMOKE_PHASE=prepare  creates the session: a MIDI track "Piano" with the "Skeleton Smoke
--                        Notes" generator (tests/daw/smoke_notes.lua) before the Skeleton
--                        Pianist VST3, Mode set to SMOKE_MODE; saves and closes it. The test
--                        then writes the plugin's settings (OSC port, score, export path) into
--                        the saved VST3 state, as a user's session would hold them.
--   SMOKE_PHASE=play     loads that session, rolls the transport for SMOKE_SECONDS, stops it,
--                        waits (at most SMOKE_WAIT_SECONDS) for the file SMOKE_WAIT_FILE (the
--                        plugin's export on stop) and closes the session.
--
-- Environment: SMOKE_SESSION_DIR, SMOKE_PHASE, SMOKE_MODE (live|anticipation|procedural),
-- SMOKE_SECONDS, SMOKE_BUNDLE_DIR (the plugin must be listed from below this folder),
-- SMOKE_WAIT_FILE, SMOKE_WAIT_SECONDS. Every result is a line "smoke: KEY=VALUE" on stdout
-- (the test timestamps the lines as they arrive); a failure is "smoke: error=MESSAGE" and a
-- non-zero exit.
io.stdout:setvbuf ("no")

local function env (k, d) local v = os.getenv (k); if v == nil or v == "" then return d end; return v end
local session_dir = assert (os.getenv ("SMOKE_SESSION_DIR"), "SMOKE_SESSION_DIR not set")
local phase = env ("SMOKE_PHASE", "")
local seconds = tonumber (env ("SMOKE_SECONDS", "6"))
local mode_name = env ("SMOKE_MODE", "live")
local bundle_dir = env ("SMOKE_BUNDLE_DIR", "")
local wait_file = env ("SMOKE_WAIT_FILE", "")
local wait_seconds = tonumber (env ("SMOKE_WAIT_SECONDS", "20"))
local modes = { live = 0, anticipation = 1, procedural = 2 }
local mode = modes[mode_name]
local session_name = "smoke"

local function result (k, v) print ("smoke: " .. k .. "=" .. tostring (v)) end
local function fail (msg)
	result ("error", msg)
	pcall (close_session)
	error (msg)
end
if mode == nil then fail ("SMOKE_MODE must be live, anticipation or procedural") end
local function mono ()
	local ok, m = pcall (function () return ARDOUR.LuaAPI.monotonic_time () end)
	return ok and m or 0
end
local function exists (path)
	local f = io.open (path, "r")
	if f then f:close (); return true end
	return false
end

if not AudioEngine:set_backend ("None (Dummy)", "ardour", "") then fail ("cannot select the Dummy backend") end

-- The Skeleton Pianist processor of the track, or nil.
local function find_plugin (track)
	local i = 0
	while true do
		local p = track:nth_plugin (i)
		if p:isnil () then return nil end
		if p:display_name () == "Skeleton Pianist" then return p end
		i = i + 1
	end
end

local function chain_of (track)
	local names = {}
	local i = 0
	while true do
		local p = track:nth_processor (i)
		if p:isnil () then break end
		names[#names + 1] = p:display_name ()
		i = i + 1
	end
	return table.concat (names, " > ")
end

local function prepare ()
	local s = create_session (session_dir, session_name, 48000)
	if not s then fail ("create_session failed") end
	result ("sample_rate", Session:nominal_sample_rate ())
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
	if plug:get_info ().type ~= ARDOUR.PluginType.VST3 then fail ("instantiated plugin is not a VST3") end
	result ("instantiated", plug:name () .. " params=" .. plug:parameter_count ())
	if not ARDOUR.LuaAPI.set_processor_param (proc, 0, mode) then fail ("cannot set Mode") end
	-- Ardour hands a parameter set here to the VST3 processor in its next process() call (the
	-- controller ignores it while processing), and the session saves the processor's own state,
	-- which is what Ardour restores the Mode from on loading: let a few hundred blocks run
	-- before saving, as a user's session does. The test checks the saved state has the Mode.
	ARDOUR.LuaAPI.usleep (1000000)

	local gen = ARDOUR.LuaAPI.new_plugin (Session, "Skeleton Smoke Notes", ARDOUR.PluginType.Lua, "")
	if gen:isnil () then fail ("Lua note generator 'Skeleton Smoke Notes' not found") end
	if track:add_processor_by_index (gen, 0, nil, true) ~= 0 then fail ("cannot add the note generator") end
	result ("chain", chain_of (track))
	if Session:save_state ("", false, false, false, false, false) ~= 0 then fail ("save_state failed") end
	close_session ()
	result ("saved", true)
end

local function play ()
	local s = load_session (session_dir, session_name)
	if not s then fail ("load_session failed") end
	local sr = Session:nominal_sample_rate ()
	result ("sample_rate", sr)
	local track = Session:route_by_name ("Piano")
	if track:isnil () then fail ("track Piano not in the session") end
	result ("chain", chain_of (track))
	local proc = find_plugin (track)
	if not proc then fail ("Skeleton Pianist not on the track after loading") end
	local v, _ = ARDOUR.LuaAPI.get_processor_param (proc, 0, true)
	result ("mode_param", v)
	if math.abs (v - mode) > 0.01 then fail ("Mode is " .. tostring (v) .. " after loading, not " .. mode) end
	-- Let the plugin's worker build its engine and report the mode's latency.
	ARDOUR.LuaAPI.usleep (500000)
	local okl, lat = pcall (function () return proc:to_insert ():effective_latency () end)
	if not okl then okl, lat = pcall (function () return proc:signal_latency () end) end
	result ("latency_samples", okl and lat or -1)

	result ("roll_requested", mono ())
	Session:request_roll (ARDOUR.TransportRequestSource.TRS_UI)
	local t0 = nil
	local polls = 0
	-- Ardour first pre-rolls the worst-case latency, then the playhead moves.
	while polls < (seconds + 10) * 100 do
		ARDOUR.LuaAPI.usleep (10000)
		polls = polls + 1
		if Session:transport_rolling () and Session:transport_sample () > 0 then
			if not t0 then t0 = polls; result ("playhead_moving", mono ()) end
			if Session:transport_sample () >= seconds * sr then break end
		end
	end
	if not t0 then fail ("the playhead never moved") end
	local rolled = Session:transport_sample ()
	result ("stop_requested", mono ())
	result ("transport_seconds_at_stop", string.format ("%.6f", rolled / sr))
	Session:request_stop (false, false, ARDOUR.TransportRequestSource.TRS_UI)
	local stop_polls = 0
	while Session:transport_rolling () and stop_polls < 500 do
		ARDOUR.LuaAPI.usleep (10000)
		stop_polls = stop_polls + 1
	end
	if Session:transport_rolling () then fail ("the transport did not stop") end
	result ("stopped_at_seconds", string.format ("%.6f", Session:transport_sample () / sr))
	result ("wall_seconds_rolling", string.format ("%.2f", (polls - t0) / 100))

	if wait_file ~= "" then
		local waited = 0
		while not exists (wait_file) and waited < wait_seconds * 100 do
			ARDOUR.LuaAPI.usleep (10000)
			waited = waited + 1
		end
		result ("waited_for_file_seconds", string.format ("%.2f", waited / 100))
		if not exists (wait_file) then fail ("no " .. wait_file .. " after " .. wait_seconds .. " s") end
		-- The export is written atomically (temporary file, then rename): once it exists it is whole.
	end
	close_session ()
	result ("closed", true)
end

if phase == "prepare" then
	prepare ()
elseif phase == "play" then
	play ()
else
	fail ("SMOKE_PHASE must be prepare or play")
end
