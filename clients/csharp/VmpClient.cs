// A host for vmp's own motion-platform protocol, revision 4 (protocol/vmp.md), for Unity and
// .NET hosts. One file, the base class library only (System.Net.Sockets), C# 6: builds with
// Mono's mcs and with any .NET SDK. Blocking calls, one thread per client. The client numbers
// the messages, does the UDP address-validation round trip and renews the proof (§2.1), and
// throws VmpException (the spec's error code and name, §5.3) for a refusal.
using System;
using System.Collections.Generic;
using System.Diagnostics;
using System.IO;
using System.Net;
using System.Net.Sockets;

namespace Vmp
{
    /// <summary>A refusal (Code 1..16, §5.3) or a link failure (Code 0: Name says which).</summary>
    public class VmpException : Exception
    {
        static readonly string[] Names = {
            "link", "bad_version", "unknown_type", "bad_length", "bad_count", "not_finite",
            "out_of_reach", "step_too_large", "wrong_state", "not_commander", "faulted",
            "bad_rate", "wrong_direction", "frame_too_long", "stale", "bad_field", "closed" };
        public readonly int Code;
        public readonly string Name;
        public readonly int Arg;
        public VmpException(int code, int arg, string message) : base(message)
        {
            Code = code;
            Arg = arg;
            Name = code >= 0 && code < Names.Length ? Names[code] : "unknown";
        }
        public VmpException(string name, string message) : base(message)
        {
            Name = name;
        }
    }

    public enum State { Parked = 0, Engaging = 1, Engaged = 2, Parking = 3, Fault = 4 }

    [Flags]
    public enum Faults : uint
    {
        None = 0, Watchdog = 0x01, OutOfReach = 0x02, StepTooLarge = 0x04, NotFinite = 0x08,
        HostLost = 0x10
    }

    public struct Actuator { public double Target, Position, Speed, Effort; public byte Flags; }

    /// <summary>A feedback message (§5.1).</summary>
    public class Feedback
    {
        public uint EchoSeq; public ulong EchoTime;
        public State State; public byte Flags; public Faults Faults;
        public double SimTime;
        public double[] Pose = new double[6], Twist = new double[6];
        public double[] SpecificForce = new double[3], AngularVelocity = new double[3];
        public Actuator[] Actuators;
        public bool Streamed { get { return (Flags & 0x02) != 0; } }

        internal Feedback(byte[] b, int len)
        {
            EchoSeq = BitConverter.ToUInt32(b, 16);
            EchoTime = BitConverter.ToUInt64(b, 20);
            State = (State)b[28];
            Flags = b[29];
            int n = BitConverter.ToUInt16(b, 30);
            Faults = (Faults)BitConverter.ToUInt32(b, 32);
            SimTime = BitConverter.ToDouble(b, 36);
            for (int i = 0; i < 6; i++) Pose[i] = BitConverter.ToDouble(b, 44 + 8 * i);
            for (int i = 0; i < 6; i++) Twist[i] = BitConverter.ToDouble(b, 92 + 8 * i);
            for (int i = 0; i < 3; i++) SpecificForce[i] = BitConverter.ToDouble(b, 140 + 8 * i);
            for (int i = 0; i < 3; i++) AngularVelocity[i] = BitConverter.ToDouble(b, 164 + 8 * i);
            n = Math.Min(n, (len - 188) / 33);
            Actuators = new Actuator[Math.Max(n, 0)];
            for (int i = 0; i < Actuators.Length; i++)
            {
                int a = 188 + 33 * i;
                Actuators[i] = new Actuator {
                    Target = BitConverter.ToDouble(b, a), Position = BitConverter.ToDouble(b, a + 8),
                    Speed = BitConverter.ToDouble(b, a + 16), Effort = BitConverter.ToDouble(b, a + 24),
                    Flags = b[a + 32] };
            }
        }
    }

    /// <summary>The platform description (§5.2), any revision.</summary>
    public class Description
    {
        public int Dof, FreeAxes, ActuatorCount;
        public double ControllerRateHz, CommandRateHz, StreamMaxHz;
        public uint WatchdogMs;
        public double MaxStep, MaxStepLinear, MaxStepAngular;
        public string Name;
        public double[] SensorPosition; // null before revision 2
        public uint ValidationLifetimeMs; // 10000 before revision 4

        internal Description(byte[] b, int len)
        {
            Dof = b[28]; FreeAxes = b[29]; ActuatorCount = BitConverter.ToUInt16(b, 30);
            ControllerRateHz = BitConverter.ToDouble(b, 32);
            CommandRateHz = BitConverter.ToDouble(b, 40);
            StreamMaxHz = BitConverter.ToDouble(b, 48);
            WatchdogMs = BitConverter.ToUInt32(b, 56);
            MaxStep = BitConverter.ToDouble(b, 60);
            MaxStepLinear = BitConverter.ToDouble(b, 68);
            MaxStepAngular = BitConverter.ToDouble(b, 76);
            int l = b[228];
            Name = System.Text.Encoding.UTF8.GetString(b, 229, l);
            int at = 229 + l + 49 * ActuatorCount;
            if (len >= at + 24)
                SensorPosition = new[] { BitConverter.ToDouble(b, at), BitConverter.ToDouble(b, at + 8),
                                         BitConverter.ToDouble(b, at + 16) };
            ValidationLifetimeMs = len >= at + 28 ? BitConverter.ToUInt32(b, at + 24) : 10000u;
        }
    }

    public sealed class VmpClient : IDisposable
    {
        const byte TPose = 0x02, TEngage = 0x03, TPark = 0x04, TReset = 0x05, TSubscribe = 0x06,
            TUnsubscribe = 0x07, TDescribe = 0x08, TPoll = 0x09, TValidate = 0x0A, TTargets = 0x01,
            TFeedback = 0x81, TDescription = 0x82, TError = 0x83, TChallenge = 0x84;
        readonly Socket sock;
        readonly bool stream;
        readonly Stopwatch clock = Stopwatch.StartNew();
        readonly byte[] rx = new byte[65536];
        readonly List<byte> tcpBuf = new List<byte>();
        uint seq;
        ulong token;
        bool haveToken;
        double validatedAt = -1;
        double lifetimeS = 10.0;
        Feedback held;
        /// <summary>Milliseconds to wait for each answer.</summary>
        public int TimeoutMs = 1000;
        /// <summary>Renew the UDP address proof unprompted every half lifetime (§2.1).</summary>
        public bool Renew = true;
        public int Challenges, Validates;

        VmpClient(Socket s, bool isStream) { sock = s; stream = isStream; }

        public static VmpClient Udp(string host, int port)
        {
            var s = new Socket(AddressFamily.InterNetwork, SocketType.Dgram, ProtocolType.Udp);
            s.Connect(Resolve(host), port); // connected: a closed port is reported (ICMP)
            return new VmpClient(s, false);
        }

        public static VmpClient Tcp(string host, int port)
        {
            var s = new Socket(AddressFamily.InterNetwork, SocketType.Stream, ProtocolType.Tcp);
            try { s.Connect(Resolve(host), port); }
            catch (SocketException e) { s.Close(); throw Link(e); }
            s.NoDelay = true;
            return new VmpClient(s, true);
        }

        static IPAddress Resolve(string host)
        {
            IPAddress a;
            if (IPAddress.TryParse(host, out a)) return a;
            foreach (var x in Dns.GetHostAddresses(host))
                if (x.AddressFamily == AddressFamily.InterNetwork) return x;
            throw new VmpException("unreachable", "no IPv4 address for " + host);
        }

        static VmpException Link(SocketException e)
        {
            if (e.SocketErrorCode == SocketError.ConnectionRefused)
                return new VmpException("unreachable", "nothing listens there: " + e.Message);
            if (e.SocketErrorCode == SocketError.TimedOut)
                return new VmpException("timeout", "no answer");
            return new VmpException("io", e.Message);
        }

        public void Dispose() { sock.Close(); }

        public Description Describe()
        {
            var d = (Description)Request(TDescribe, new byte[0]);
            lifetimeS = d.ValidationLifetimeMs / 1000.0;
            return d;
        }
        public Feedback Poll() { return (Feedback)Request(TPoll, new byte[0]); }
        public Feedback Engage() { return (Feedback)Request(TEngage, new byte[0]); }
        public Feedback Park() { return (Feedback)Request(TPark, new byte[0]); }
        public Feedback Reset() { return (Feedback)Request(TReset, new byte[0]); }
        public Feedback Unsubscribe() { return (Feedback)Request(TUnsubscribe, new byte[0]); }
        public Feedback Subscribe(int rateHz)
        {
            return (Feedback)Request(TSubscribe, BitConverter.GetBytes((ushort)rateHz));
        }
        public Feedback Pose(double[] p)
        {
            if (p.Length != 6) throw new ArgumentException("a pose has 6 values");
            var b = new byte[48];
            for (int i = 0; i < 6; i++) BitConverter.GetBytes(p[i]).CopyTo(b, 8 * i);
            return (Feedback)Request(TPose, b);
        }
        public Feedback Targets(double[] t)
        {
            var b = new byte[2 + 8 * t.Length];
            BitConverter.GetBytes((ushort)t.Length).CopyTo(b, 0);
            for (int i = 0; i < t.Length; i++) BitConverter.GetBytes(t[i]).CopyTo(b, 2 + 8 * i);
            return (Feedback)Request(TTargets, b);
        }

        /// <summary>Poll until State is `want`; throws on a fault (unless waited for) or after
        /// timeoutMs.</summary>
        public Feedback WaitFor(State want, int timeoutMs = 30000)
        {
            double end = Now() + timeoutMs / 1000.0;
            while (true)
            {
                var fb = Poll();
                if (fb.State == want) return fb;
                if (fb.State == State.Fault && want != State.Fault)
                    throw new VmpException("fault_latched", "fault: " + fb.Faults);
                if (Now() > end) throw new VmpException("timeout", "still " + fb.State);
                System.Threading.Thread.Sleep(50);
            }
        }

        /// <summary>The next streamed feedback (after Subscribe), or null after timeoutMs.</summary>
        public Feedback ReadStream(int timeoutMs)
        {
            if (held != null) { var h = held; held = null; return h; }
            double end = Now() + timeoutMs / 1000.0;
            while (true)
            {
                int left = (int)((end - Now()) * 1000);
                if (left <= 0) return null;
                int n = Receive(left);
                if (n >= 188 && rx[3] == TFeedback && (rx[29] & 0x02) != 0) return new Feedback(rx, n);
            }
        }

        double Now() { return clock.Elapsed.TotalSeconds; }

        byte[] Header(byte type, uint s, ulong stamp, int bodyLen)
        {
            var m = new byte[16 + bodyLen];
            m[0] = (byte)'V'; m[1] = (byte)'M'; m[2] = 1; m[3] = type;
            BitConverter.GetBytes(s).CopyTo(m, 4);
            BitConverter.GetBytes(stamp).CopyTo(m, 8);
            return m;
        }

        void Send(byte[] m)
        {
            try
            {
                if (stream)
                {
                    var f = new byte[m.Length + 2];
                    BitConverter.GetBytes((ushort)m.Length).CopyTo(f, 0);
                    m.CopyTo(f, 2);
                    sock.Send(f);
                }
                else sock.Send(m);
            }
            catch (SocketException e) { throw Link(e); }
        }

        /// <summary>One whole message into rx; its length.</summary>
        int Receive(int timeoutMs)
        {
            while (true)
            {
                if (stream && tcpBuf.Count >= 2)
                {
                    int len = tcpBuf[0] | (tcpBuf[1] << 8);
                    if (tcpBuf.Count >= len + 2)
                    {
                        tcpBuf.CopyTo(2, rx, 0, len);
                        tcpBuf.RemoveRange(0, len + 2);
                        return len;
                    }
                }
                if (!sock.Poll(Math.Max(timeoutMs, 1) * 1000, SelectMode.SelectRead))
                    throw new VmpException("timeout", "no answer within " + timeoutMs + " ms");
                int k;
                try { k = sock.Receive(rx); }
                catch (SocketException e) { throw Link(e); }
                if (!stream) return k;
                if (k == 0) throw new VmpException("connection_closed", "the controller closed");
                for (int i = 0; i < k; i++) tcpBuf.Add(rx[i]);
            }
        }

        /// <summary>Send m and wait for the answer echoing (s, stamp) (a challenge: s).</summary>
        int Exchange(byte[] m, uint s, ulong stamp)
        {
            Send(m);
            double end = Now() + TimeoutMs / 1000.0;
            while (true)
            {
                int left = (int)((end - Now()) * 1000);
                if (left <= 0) throw new VmpException("timeout", "no answer to message " + s);
                int n = Receive(left);
                if (n < 16 || rx[0] != 'V' || rx[1] != 'M') continue;
                if (rx[3] == TChallenge) { if (BitConverter.ToUInt32(rx, 4) == s) return n; continue; }
                if (n < 32) continue;
                if (rx[3] == TError && rx[28] == 16) throw new VmpException(16, rx[30], "closed");
                if (rx[3] == TFeedback && (rx[29] & 0x02) != 0) { held = new Feedback(rx, n); continue; }
                if (BitConverter.ToUInt32(rx, 16) == s && BitConverter.ToUInt64(rx, 20) == stamp) return n;
            }
        }

        bool Validate()
        {
            uint s = ++seq;
            ulong stamp = (ulong)clock.ElapsedTicks;
            var m = Header(TValidate, s, stamp, 8);
            BitConverter.GetBytes(token).CopyTo(m, 16);
            Validates++;
            Exchange(m, s, stamp);
            if (rx[3] == TChallenge) { token = BitConverter.ToUInt64(rx, 8); return false; }
            if (rx[3] == TFeedback) { validatedAt = Now(); return true; }
            throw Refusal();
        }

        VmpException Refusal()
        {
            if (rx[3] != TError) return new VmpException("protocol", "unexpected type " + rx[3]);
            return new VmpException(rx[28], BitConverter.ToUInt16(rx, 30),
                "refused: code " + rx[28] + ", arg " + BitConverter.ToUInt16(rx, 30));
        }

        object Request(byte type, byte[] body)
        {
            if (!stream && Renew && haveToken && validatedAt >= 0 && Now() - validatedAt > lifetimeS / 2)
            {
                if (!Validate()) Validate(); // renew unprompted; a challenge brings a new token
            }
            uint s = ++seq;
            ulong stamp = (ulong)clock.ElapsedTicks;
            var m = Header(type, s, stamp, body.Length);
            body.CopyTo(m, 16);
            for (int attempt = 0; ; attempt++)
            {
                int n = Exchange(m, s, stamp);
                if (rx[3] == TChallenge)
                {
                    if (attempt >= 3) throw new VmpException("timeout", "validation keeps failing");
                    // Not acted on: validate with its token, send the same message again.
                    Challenges++;
                    token = BitConverter.ToUInt64(rx, 8);
                    haveToken = true;
                    Validate();
                    continue;
                }
                if (rx[3] == TFeedback) return new Feedback(rx, n);
                if (rx[3] == TDescription) return new Description(rx, n);
                throw Refusal();
            }
        }
    }
}
