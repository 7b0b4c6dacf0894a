// The last stream to the top's AXI4-Stream output: TDATA the word in its low bits
// (widened to whole bytes), TLAST on the last of every frame's WORDS words.
`default_nettype none
module sq_axis_output #(
  parameter integer WIDTH = 8,
  parameter integer AXIS_WIDTH = 8,
  parameter integer WORDS = 1
) (
  input  wire                  ap_clk,
  input  wire                  ap_rst_n,
  input  wire [WIDTH-1:0]      in_tdata,
  input  wire                  in_tvalid,
  output wire                  in_tready,
  output wire [AXIS_WIDTH-1:0] out_tdata,
  output wire                  out_tvalid,
  input  wire                  out_tready,
  output wire                  out_tlast
);
  localparam integer CB = WORDS > 1 ? $clog2(WORDS) : 1;
  localparam integer LAST_I = WORDS - 1;
  localparam [CB-1:0] LAST = LAST_I[CB-1:0];
  reg [CB-1:0] word;
  generate
    if (AXIS_WIDTH > WIDTH) begin : g_pad
      assign out_tdata = {{(AXIS_WIDTH-WIDTH){1'b0}}, in_tdata};
    end else begin : g_same
      assign out_tdata = in_tdata;
    end
  endgenerate
  assign out_tvalid = in_tvalid;
  assign in_tready = out_tready;
  assign out_tlast = word == LAST;
  always @(posedge ap_clk) begin
    if (!ap_rst_n) word <= {CB{1'b0}};
    else if (in_tvalid && out_tready) word <= word == LAST ? {CB{1'b0}} : word + 1'b1;
  end
endmodule
`default_nettype wire
