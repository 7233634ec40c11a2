// The tested session and failure cases of the C# client (see README.md):
//   mcs -out:example.exe Example.cs VmpClient.cs && mono example.exe udp 127.0.0.1 7400 CASE
// CASE: session (default), unreachable, bad_pose, watchdog, lapsed. Prints `PASS name: detail`
// per check; exits 1 on the first failure.
using System;
using System.Threading;
using Vmp;

static class Example
{
    static void Pass(string name, string detail) { Console.WriteLine("PASS " + name + ": " + detail); }

    static void Check(bool ok, string what)
    {
        if (!ok) { Console.Error.WriteLine("FAIL " + what); Environment.Exit(1); }
    }

    static void Session(VmpClient c)
    {
        var d = c.Describe();
        Pass("describe", d.Name + ", " + d.ActuatorCount + " actuators, lifetime " + d.ValidationLifetimeMs + " ms");
        c.Engage();
        c.WaitFor(State.Engaged);
        Pass("engage", "engaged");
        double top = 0;
        for (int k = 0; k < 100; k++)
        {
            var fb = c.Pose(new[] { 0, 0, 0.01 * Math.Sin(2 * Math.PI * k / 100.0), 0, 0, 0 });
            top = Math.Max(top, fb.Pose[2]);
            Thread.Sleep(10);
        }
        var last = c.Poll();
        Check(last.State == State.Engaged && last.Faults == Faults.None && top > 0.002, "poses");
        Pass("poses", "100 accepted, highest heave " + top.ToString("F4") + " m");
        c.Park();
        c.WaitFor(State.Parked);
        Pass("park", "parked");
    }

    static void BadPose(VmpClient c)
    {
        c.Engage();
        c.WaitFor(State.Engaged);
        try { c.Pose(new double[] { 0, 0, 5.0, 0, 0, 0 }); Check(false, "bad pose accepted"); }
        catch (VmpException e) { Check(e.Name == "step_too_large", "bad pose: " + e.Name); Pass("bad pose", e.Name + ", arg " + e.Arg); }
        var fb = c.Poll();
        Check((fb.Faults & Faults.StepTooLarge) != 0 && fb.State == State.Engaged, "fault latched");
        Pass("fault latched", fb.Faults + ", still engaged");
        c.Park();
        c.WaitFor(State.Parked);
        try { c.Engage(); Check(false, "engage accepted"); }
        catch (VmpException e) { Check(e.Name == "faulted", "engage refused: " + e.Name); Pass("engage refused", e.Name); }
        Check(c.Reset().Faults == Faults.None, "reset");
        Pass("reset", "faults cleared");
    }

    static void Watchdog(VmpClient c)
    {
        var d = c.Describe();
        c.Engage();
        c.WaitFor(State.Engaged);
        Thread.Sleep((int)(2 * d.WatchdogMs));
        var fb = c.Poll();
        Check(fb.State == State.Fault && (fb.Faults & Faults.Watchdog) != 0, "watchdog");
        Pass("watchdog", fb.State + ", " + fb.Faults);
        try { c.Pose(new double[6]); Check(false, "pose accepted"); }
        catch (VmpException e) { Check(e.Name == "wrong_state", "pose after watchdog: " + e.Name); Pass("pose after watchdog", e.Name); }
        c.Reset();
        c.WaitFor(State.Parked);
        Pass("recovered", "reset, parked");
    }

    static void Lapsed(VmpClient c)
    {
        c.Renew = false;
        var d = c.Describe();
        int before = c.Challenges;
        Thread.Sleep((int)(d.ValidationLifetimeMs * 3 / 2));
        c.Poll();
        Check(c.Challenges == before + 1, "challenged again");
        Pass("lapsed proof", "challenged, re-validated");
        c.Renew = true;
        before = c.Challenges;
        for (int k = 0; k < d.ValidationLifetimeMs * 3 / 50; k++) { c.Poll(); Thread.Sleep(50); }
        Check(c.Challenges == before, "renewal");
        Pass("renewal", c.Validates + " validates, no challenge");
    }

    static int Main(string[] args)
    {
        string transport = args.Length > 0 ? args[0] : "udp";
        string host = args.Length > 1 ? args[1] : "127.0.0.1";
        int port = args.Length > 2 ? int.Parse(args[2]) : 7400;
        string which = args.Length > 3 ? args[3] : "session";
        try
        {
            if (which == "unreachable")
            {
                try
                {
                    using (var u = transport == "tcp" ? VmpClient.Tcp(host, port) : VmpClient.Udp(host, port))
                    {
                        u.TimeoutMs = 500;
                        u.Describe();
                    }
                    Check(false, "unreachable: answered");
                }
                catch (VmpException e)
                {
                    Check(e.Name == "unreachable" || e.Name == "timeout", "unreachable: " + e.Name);
                    Pass("unreachable " + transport, e.Name);
                }
                return 0;
            }
            using (var c = transport == "tcp" ? VmpClient.Tcp(host, port) : VmpClient.Udp(host, port))
            {
                if (which == "bad_pose") BadPose(c);
                else if (which == "watchdog") Watchdog(c);
                else if (which == "lapsed") Lapsed(c);
                else Session(c);
            }
            return 0;
        }
        catch (VmpException e)
        {
            Console.Error.WriteLine("FAIL " + which + ": " + e.Name + ": " + e.Message);
            return 1;
        }
    }
}
