// The thresholds of the matrix, vector and thresholding units (FINN MultiThreshold),
// combinational: value pe's activation is the number of its LEVELS thresholds that
// fire (value >= t for an increasing channel, value <= t for a decreasing one), plus
// OUT_OFFSET (the quantizer's qmin). `thresholds` holds per PE one word of LEVELS
// T_BITS-bit signed thresholds (level l at bits [l T_BITS, (l + 1) T_BITS)) and above
// them the channel's direction bit (1: increasing).
`default_nettype none
module sq_activate #(
  parameter integer PE = 1,
  parameter integer VALUE_BITS = 8,   // signed values
  parameter integer LEVELS = 1,
  parameter integer T_BITS = 8,
  parameter integer OUT_BITS = 1,
  parameter integer OUT_OFFSET = 0
) (
  input  wire [PE*VALUE_BITS-1:0]         values,
  input  wire [PE*(LEVELS*T_BITS+1)-1:0]  thresholds,
  output reg  [PE*OUT_BITS-1:0]           activations
);
  localparam integer TW = LEVELS * T_BITS + 1;                      // one PE's threshold word
  localparam integer CMP = (VALUE_BITS > T_BITS ? VALUE_BITS : T_BITS) + 1;
  localparam integer CB = $clog2(LEVELS + 1) + 1;                   // the count, signed
  localparam signed [31:0] OFFSET = OUT_OFFSET;
  integer pe, l;
  reg signed [CMP-1:0] v, t;
  reg [CB-1:0] fired;
  reg increasing;
  // verilator lint_off UNUSED
  reg signed [31:0] code;  // the low OUT_BITS are the activation
  // verilator lint_on UNUSED
  always @* begin
    activations = {PE*OUT_BITS{1'b0}};
    for (pe = 0; pe < PE; pe = pe + 1) begin
      v = {{(CMP - VALUE_BITS){values[pe*VALUE_BITS + VALUE_BITS - 1]}}, values[pe*VALUE_BITS +: VALUE_BITS]};
      increasing = thresholds[pe*TW + TW - 1];
      fired = {CB{1'b0}};
      for (l = 0; l < LEVELS; l = l + 1) begin
        t = {{(CMP - T_BITS){thresholds[pe*TW + l*T_BITS + T_BITS - 1]}}, thresholds[pe*TW + l*T_BITS +: T_BITS]};
        if (increasing ? v >= t : v <= t) fired = fired + 1'b1;
      end
      code = OFFSET + $signed({{(32 - CB){1'b0}}, fired});
      activations[pe*OUT_BITS +: OUT_BITS] = code[OUT_BITS-1:0];
    end
  end
endmodule
`default_nettype wire
